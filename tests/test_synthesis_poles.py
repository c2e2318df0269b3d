"""Filter poles: a bank-wide list gives each row its first `order` poles
(FaultDetectionTools.jl's convention), complex poles only in conjugate pairs.

Yuan et al., IJC 1997, as in FaultDetectionTools.jl test/test_efdisyn.jl
("weak synthesis with pole assignment"): 4 states, 1 control, 8 faults, 3
outputs; the published least orders of the 18 weak rows are 14 x 2 and
4 x 1 (total 32), with and without `poles = [-5, -5]`. The checking code is
ours; fdi_oracle confirms the least orders independently.
"""
import numpy as np
import pytest
import sympy as sp

from codegen import FDIModel, SynthesisError, achievable_specs, synthesize
from tvcfdi.main import main
from fdi_checks import assert_exact_decoupling, assert_proper_stable
import fdi_oracle

YUAN_A = [[-1, 1, 0, 0], [1, -2, 1, 0], [0, 1, -2, 1], [0, 0, 1, -2]]
YUAN_BF = [[1, 0, 0, 0, 1, 0, 0, 0], [0, 1, 0, 0, -1, 1, 0, 0],
           [0, 0, 1, 0, 0, -1, 1, 0], [0, 0, 0, 1, 0, 0, -1, 1]]
YUAN_C = [[1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
ROW = [0, 0, 0, 1, 0, 0, 1, 1]


@pytest.fixture(scope="module")
def yuan():
    return FDIModel.from_ss(YUAN_A, [[1], [0], [0], [0]], None, YUAN_BF, YUAN_C, name="yuan")


def roots(f):
    return sorted(np.roots([float(c) for c in f.denominator]).tolist(), key=lambda z: (z.real, z.imag))


def test_issue_reproduction_keeps_the_least_order(yuan):
    plain = synthesize(yuan, [ROW], freqs=None)[0]
    placed = synthesize(yuan, [ROW], poles=[-5, -6], freqs=None)[0]
    assert plain.order == placed.order == 1
    assert fdi_oracle.min_degree(yuan, tuple(ROW), None) == 1
    assert placed.denominator == (1, 5)  # the first pole of the list
    assert_exact_decoupling(placed)
    assert_proper_stable(placed)


@pytest.mark.parametrize("poles", [None, [-5, -5], [-5, -6]])
def test_yuan_weak_bank_orders_match_the_published_ones(yuan, poles):
    spec = achievable_specs(yuan, None)
    assert len(spec) == 18
    bank = synthesize(yuan, spec, poles=poles, freqs=None)
    orders = [f.order for f in bank]
    assert sorted(orders) == [1] * 4 + [2] * 14 and sum(orders) == 32
    if poles is not None:
        for f in bank:
            assert [z.real for z in roots(f)] == pytest.approx(sorted(poles[:f.order]))
    for f in bank[:3]:
        assert_exact_decoupling(f, symbolic=False)
        assert_proper_stable(f)


def test_yuan_strong_bank_orders_match_the_published_ones(yuan):
    """Strong (DC) synthesis: 12 rows, orders [2, 2, 1, 2, 2, 1, 1, 1, 2, 2, 2, 2]
    in FaultDetectionTools.jl's row order: 4 x 1 and 8 x 2 here too."""
    spec = achievable_specs(yuan)
    orders = [f.order for f in synthesize(yuan, spec, poles=[-5, -6])]
    assert sorted(orders) == [1] * 4 + [2] * 8


def test_orders_agree_with_the_oracle(yuan):
    spec = achievable_specs(yuan, None)
    bank = synthesize(yuan, spec[:6], poles=[-3, -4], freqs=None)
    for row, f in zip(spec[:6], bank):
        assert f.order == fdi_oracle.min_degree(yuan, tuple(row), None)


def test_short_list_names_the_row_and_the_count(yuan):
    spec = [ROW, [1, 1, 0, 0, 1, 1, 0, 0]]  # orders 1 and 2
    with pytest.raises(SynthesisError, match=r"spec row 1\): least order 2, needs 2 poles"):
        synthesize(yuan, spec, poles=[-5], freqs=None)
    assert synthesize(yuan, spec[:1], poles=[-5], freqs=None)[0].order == 1


def test_complex_poles_must_be_conjugate_pairs(yuan):
    with pytest.raises(SynthesisError, match=r"no conjugate \(-1-1j\)"):
        synthesize(yuan, [ROW], poles=[-1 + 1j, -2], freqs=None)
    with pytest.raises(SynthesisError, match="left half-plane"):
        synthesize(yuan, [ROW], poles=[1j, -1j], freqs=None)


def test_conjugate_pair_gives_real_coefficients(yuan):
    row2 = [1, 1, 0, 0, 1, 1, 0, 0]
    f = synthesize(yuan, [row2], poles=[-1 - 2j, -3, -1 + 2j], freqs=None)[0]
    assert f.denominator == (1, 2, 5)  # (s+1)^2 + 4: the pair, in list order first
    assert all(sp.sympify(c).is_real for num in f.numerators for c in num)
    assert_exact_decoupling(f)
    # a first-order row skips the pair for the next real pole
    g = synthesize(yuan, [ROW], poles=[-1 - 2j, -3, -1 + 2j], freqs=None)[0]
    assert g.denominator == (1, 3)
    with pytest.raises(SynthesisError, match="cannot make exactly 1: add a real pole"):
        synthesize(yuan, [ROW], poles=[-1 - 2j, -1 + 2j], freqs=None)


def test_per_row_lists_keep_working(yuan):
    spec = [ROW, [1, 1, 0, 0, 1, 1, 0, 0]]
    bank = synthesize(yuan, spec, poles=[[-7], [-2, -3]], freqs=None)
    assert [f.denominator for f in bank] == [(1, 7), (1, 5, 6)]
    with pytest.raises(SynthesisError, match=r"poles\[1\]: complex pole"):
        synthesize(yuan, spec, poles=[[-7], [-2, -1 + 1j]], freqs=None)
    with pytest.raises(SynthesisError, match="2 pole lists for 1 spec rows"):
        synthesize(yuan, spec[:1], poles=[[-7], [-2, -3]], freqs=None)


YUAN_TOML = """
[model]
name = "yuan"
[states]
{states}
[controls]
u = {{}}
[faults]
{faults}
[outputs]
y1 = {{ equation = "x1" }}
y2 = {{ equation = "x3" }}
y3 = {{ equation = "x4" }}
"""


def _yuan_file(tmp_path):
    names = [f"x{i + 1}" for i in range(4)]
    states = []
    for i in range(4):
        terms = [f"{a} * {names[j]}" for j, a in enumerate(YUAN_A[i]) if a]
        terms += [f"{b} * f{k + 1}" for k, b in enumerate(YUAN_BF[i]) if b]
        terms += ["u"] if i == 0 else []
        states.append(f'{names[i]} = {{ derivative = "{" + ".join(terms)}" }}')
    path = tmp_path / "yuan.toml"
    path.write_text(YUAN_TOML.format(states="\n".join(states),
                                     faults="\n".join(f"f{k + 1} = {{}}" for k in range(8))))
    return path


def test_cli_poles(tmp_path, capsys):
    path = str(_yuan_file(tmp_path))
    code = main(["synthesize", path, "--weak", "--json", "--spec", str(ROW).join("[]"),
                 "--poles", "[-5, -6]"])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert '"order": 1' in out.out
    code = main(["synthesize", path, "--weak", "--spec", str(ROW).join("[]"),
                 "--poles", '["-1+1j", -2]'])
    out = capsys.readouterr()
    assert code == 2 and out.out == ""
    assert "complex pole (-1+1j) has no conjugate" in out.err and "Traceback" not in out.err
    code = main(["synthesize", path, "--weak", "--spec", str(ROW).join("[]"), "--poles", '["x"]'])
    out = capsys.readouterr()
    assert code == 2 and "'x' is not a pole" in out.err


@pytest.mark.parametrize("coeffs, stable", [
    ([1, 1, 1, 1], False),          # (s + 1)(s^2 + 1): roots at +-i, np.roots gives real part -7.8e-16
    ([1, 0, 1], False), ([1, 0], False), ([1, -2], False), ([1, 2], True), ([1, 3, 3, 1], True),
    ([1, 2, 2], True), ([5], True), ([1, 1, 2, 8], False),   # s^3 + s^2 + 2s + 8: a right-half-plane pair
])
def test_hurwitz_test_is_exact(coeffs, stable):
    from codegen.fdi.polymatrix import is_hurwitz
    assert is_hurwitz(coeffs) is stable
    assert is_hurwitz([sp.Rational(c, 3) for c in coeffs]) is stable


def test_a_plant_pole_on_the_imaginary_axis_is_not_taken_as_a_filter_pole():
    """The natural entry (s + 1)(s^2 + 1) was taken as Hurwitz (np.roots real parts -7.8e-16):
    a residual with poles at +-i, marginally stable; now the default poles are used."""
    s = sp.Symbol("s")
    m = FDIModel.from_tf(sp.Matrix([1 / ((s + 1) * (s**2 + 1)), 1]), None, sp.eye(2), s)
    f = synthesize(m, [[1, 0]])[0]
    den = sp.Poly(f.denominator, s)
    assert all(sp.re(r) < 0 for r in sp.roots(den, multiple=True)), den
    assert_proper_stable(f)
