"""The algorithm is general: textbook cases and random small LTI models."""
import numpy as np
import pytest
import sympy as sp
from hypothesis import HealthCheck, given, settings, strategies as st

from codegen import FDIModel, SynthesisError, achievable_specs, fault_signature, synthesize
from fdi_checks import assert_exact_decoupling, assert_proper_stable, assert_signature, assert_unit_dc
import fdi_oracle

s = sp.Symbol("s")


def rows(a):
    return {tuple(r) for r in a.tolist()}


def test_unstable_plant_gets_stable_filters():
    """y1 = u/(s-1) + f1, y2 = u/(s-1) + f2: the nullspace vector carries the
    unstable pole, so the coprime factor must move it."""
    Gu = sp.Matrix([1 / (s - 1), 1 / (s - 1)])
    m = FDIModel.from_tf(Gu, None, sp.eye(2), s, name="unstable")
    assert rows(achievable_specs(m)) == {(1, 0), (0, 1), (1, 1)}
    bank = synthesize(m, np.eye(2, dtype=int))
    assert_signature(bank, [[1, 0], [0, 1]])
    for f in bank:
        assert_exact_decoupling(f)
        assert_proper_stable(f)
        assert_unit_dc(f)
    assert [f.order for f in bank] == [1, 1]


def test_requested_poles_are_used():
    Gu = sp.Matrix([1 / (s - 1), 1 / (s - 1)])
    m = FDIModel.from_tf(Gu, None, sp.eye(2), s)
    f = synthesize(m, [[1, 0]], poles=[-5])[0]
    assert f.denominator == (1, 5)
    with pytest.raises(SynthesisError, match="left half-plane"):
        synthesize(m, [[1, 0]], poles=[2])
    with pytest.raises(SynthesisError, match="needs 1"):
        synthesize(m, [[1, 0]], poles=[])


def test_no_solution_names_the_fault():
    """One output, one disturbance: nothing can decouple d and still see f."""
    m = FDIModel.from_tf(sp.Matrix([1 / (s + 1)]), sp.Matrix([1 / (s + 2)]), sp.Matrix([[1]]), s,
                         faults=["f_sensor"], disturbances=["d_load"])
    assert achievable_specs(m).shape == (0, 1)
    with pytest.raises(SynthesisError, match="f_sensor") as err:
        synthesize(m, [[1]])
    assert "d_load" in str(err.value)
    assert isinstance(err.value, ValueError)


def test_triplex_sensor_redundancy():
    """Three sensors of one state with a disturbance: no single-sensor
    residual decouples d, every pair/triple does (majority voting)."""
    a = sp.Symbol("a", positive=True)
    m = FDIModel.from_ss([[-a]], [[1]], [[1]], [[0, 0, 0]], [[1], [1], [1]],
                         Df=sp.eye(3), parameters={"a": 3.0}, faults=["f1", "f2", "f3"])
    expected = {(1, 1, 0), (1, 0, 1), (0, 1, 1), (1, 1, 1)}
    assert rows(achievable_specs(m)) == expected == fdi_oracle.achievable(m)
    bank = synthesize(m, [[1, 1, 0], [1, 0, 1], [0, 1, 1]])
    assert_signature(bank, [[1, 1, 0], [1, 0, 1], [0, 1, 1]])
    assert all(f.order == 0 for f in bank)
    with pytest.raises(SynthesisError, match="f1"):
        synthesize(m, [[1, 0, 0]])


def test_more_faults_than_outputs():
    """Two outputs, three faults: no fault can be isolated alone."""
    m = FDIModel.from_ss([[-1, 0], [1, -2]], [[1], [0]], None, [[1, 0, 0], [0, 1, 0]],
                         [[1, 0], [0, 1]], Df=[[0, 0, 1], [0, 0, 0]])
    got = rows(achievable_specs(m))
    assert got == fdi_oracle.achievable(m)
    assert not any(sum(r) == 1 for r in got) and (1, 1, 1) in got
    for row in got:
        f = synthesize(m, [row])[0]
        assert_exact_decoupling(f)
        assert_proper_stable(f)
        assert f.order == fdi_oracle.min_degree(m, row)


def test_weak_row_gives_minus_one_entries():
    """A fault through a derivative is seen only transiently: Eq. 8 entry -1."""
    Gu = sp.Matrix([1 / (s + 1), 1 / (s + 1)])
    m = FDIModel.from_tf(Gu, None, sp.Matrix([[s / (s + 2), 0], [0, 1]]), s)
    assert rows(achievable_specs(m)) == {(0, 1)} == fdi_oracle.achievable(m)
    assert rows(achievable_specs(m, freqs=None)) == {(1, 0), (0, 1), (1, 1)}
    bank = synthesize(m, [[1, 0]], freqs=None)
    assert fault_signature(bank).tolist() == [[-1, 0]]
    with pytest.raises(SynthesisError, match="zero gain"):
        synthesize(m, [[1, 0]])


def test_symbolic_parameters_without_values():
    """Coefficients stay symbolic; analysis uses generic values."""
    k, tau = sp.symbols("k tau", positive=True)
    m = FDIModel.from_tf(sp.Matrix([k / (tau * s + 1), k / (tau * s + 1)]), None, sp.eye(2), s)
    f = synthesize(m, [[1, 0]])[0]
    assert f.denominator[-1].free_symbols == {tau}
    assert_exact_decoupling(f)


# --------------------------------------------------------------- property based
@st.composite
def small_models(draw):
    n = draw(st.integers(1, 3))
    p = draw(st.integers(1, 3))
    mu = draw(st.integers(0, 1))
    md = draw(st.integers(0, 1))
    mf = draw(st.integers(1, 3))
    ints = st.integers(-2, 2)
    mat = lambda r, c: [[draw(ints) for _ in range(c)] for _ in range(r)]
    A = mat(n, n)
    for i in range(n):  # stable: lower triangular part random, diagonal negative
        for j in range(i + 1, n):
            A[i][j] = 0
        A[i][i] = -draw(st.integers(1, 4))
    return FDIModel.from_ss(A, mat(n, mu) if mu else None, mat(n, md) if md else None,
                            mat(n, mf), mat(p, n), Df=mat(p, mf))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_models())
def test_random_models_agree_with_the_oracle(m):
    """achievable_specs equals the independent oracle; every achievable row
    synthesises exactly with the least order, every other row raises."""
    if not fdi_oracle.controllable(m):
        return  # the two formulations differ on uncontrollable modes (documented)
    got = rows(achievable_specs(m))
    assert got == fdi_oracle.achievable(m)
    for row in [r for r in np.ndindex(*(2,) * m.mf) if any(r)]:
        if row in got:
            f = synthesize(m, [row])[0]
            assert f.order == fdi_oracle.min_degree(m, row)
            assert_exact_decoupling(f, symbolic=False)
            assert_proper_stable(f)
            assert_signature(synthesize(m, [row]), [row])
        else:
            with pytest.raises(SynthesisError):
                synthesize(m, [row])
