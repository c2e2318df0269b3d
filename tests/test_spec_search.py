"""The closure search of achievable_specs equals the enumeration of every
row (same rows, same order) and the independent oracle."""
import random

import numpy as np
import pytest
import sympy as sp

from codegen import FDIModel, achievable_specs
from codegen.config import load_config
from codegen.apps.fly_safe import BUILTIN_MODELS, builtin_model
import fdi_oracle

FREQS = [(0,), None, (0, 3), (2.5,)]


def random_model(seed):
    """A random model with 1-4 states and up to 6 faults: actuator columns
    with repeats (so faults can coincide), sensor faults, sometimes a
    disturbance, a control with feedthrough, an uncontrollable mode."""
    rng = random.Random(seed)
    n, p, mf = rng.randint(1, 4), rng.randint(1, 4), rng.randint(1, 6)
    mu, md = rng.randint(0, 1), rng.randint(0, 2)
    small = lambda: rng.choice([0, 0, 1, -1, 2])
    A = [[small() if j < i else 0 for j in range(n)] for i in range(n)]
    for i in range(n):
        A[i][i] = -rng.randint(1, 4)
    mat = lambda r, c: [[small() for _ in range(c)] for _ in range(r)]
    Bf, Df = mat(n, mf), [[0] * mf for _ in range(p)]
    for j in range(mf):
        if rng.random() < 0.4:  # a sensor fault instead
            Bf = [row[:j] + [0] + row[j + 1:] for row in Bf]
            Df[rng.randrange(p)][j] = 1
        elif j and rng.random() < 0.2:  # the same direction as an earlier fault
            k = rng.randrange(j)
            for row in Bf:
                row[j] = row[k]
    return FDIModel.from_ss(A, mat(n, mu) if mu else None, mat(n, md) if md else None, Bf,
                            mat(p, n), Du=mat(p, mu) if mu else None,
                            Dd=mat(p, md) if md else None, Df=Df, name=f"random{seed}")


def random_tf_model(seed):
    """A random transfer-matrix model whose entries have zeros at DC and at
    s = +-3i, so strong and weak detection differ."""
    rng = random.Random(seed)
    s = sp.Symbol("s")
    entries = [0, 0, 1, 1 / (s + 1), 2 / (s + 3), s / (s + 2), (s**2 + 9) / (s + 1) ** 2,
               (s + 1) / (s + 4), s / ((s + 1) * (s + 2))]
    p, mf, md = rng.randint(2, 3), rng.randint(2, 4), rng.randint(0, 1)
    mat = lambda c: sp.Matrix(p, c, lambda i, j: rng.choice(entries))
    Gf = mat(mf)
    for j in range(mf):
        if not any(Gf[:, j]):
            Gf[rng.randrange(p), j] = 1
    return FDIModel.from_tf(mat(1), mat(md) if md else None, Gf, s, name=f"random_tf{seed}")


def test_tf_models_have_strong_only_and_weak_only_rows():
    differ = [seed for seed in range(30) if len(achievable_specs(random_tf_model(seed)))
              != len(achievable_specs(random_tf_model(seed), None))]
    assert len(differ) >= 5  # the comparison below covers zeros at the test frequencies


@pytest.mark.parametrize("make, seed", [(random_model, k) for k in range(40)]
                         + [(random_tf_model, k) for k in range(20)])
def test_random_models_closure_equals_enumeration(make, seed):
    m = make(seed)
    for freqs in FREQS:
        closure = achievable_specs(m, freqs)
        assert closure.tolist() == achievable_specs(m, freqs, method="enumerate").tolist(), freqs


@pytest.mark.parametrize("seed", range(0, 40, 5))
def test_random_models_closure_equals_the_oracle(seed):
    m = random_model(seed)
    if not fdi_oracle.controllable(m):
        pytest.skip("uncontrollable: the transfer-matrix oracle ignores those modes (documented)")
    got = {tuple(r) for r in achievable_specs(m).tolist()}
    assert got == fdi_oracle.achievable(m)


@pytest.mark.parametrize("seed", range(0, 30, 10))
def test_random_tf_models_closure_equals_the_oracle(seed):
    m = random_tf_model(seed)
    for freqs in ((0,), (3,)):
        got = {tuple(r) for r in achievable_specs(m, freqs).tolist()}
        assert got == fdi_oracle.achievable(m, freqs), freqs


@pytest.mark.parametrize("name", sorted(BUILTIN_MODELS))
def test_builtin_models_closure_equals_enumeration(name):
    m = builtin_model(name, load_config(), "pitch")
    for freqs in ((0,), None):
        assert (achievable_specs(m, freqs).tolist()
                == achievable_specs(m, freqs, method="enumerate").tolist())


def test_yuan_counts_and_order():
    """Yuan et al. (1997) as in FaultDetectionTools.jl test_efdisyn.jl: 12
    strong (DC) and 18 weak achievable rows."""
    from test_synthesis_poles import YUAN_A, YUAN_BF, YUAN_C

    m = FDIModel.from_ss(YUAN_A, [[1], [0], [0], [0]], None, YUAN_BF, YUAN_C)
    for freqs, count in (((0,), 12), (None, 18)):
        got = achievable_specs(m, freqs)
        assert len(got) == count
        assert got.tolist() == achievable_specs(m, freqs, method="enumerate").tolist()
        keys = [(sum(r), [-x for x in r]) for r in got.tolist()]
        assert keys == sorted(keys)  # fewest ones first, then descending binary


def test_symbolic_model_and_no_faults_detectable():
    k = sp.Symbol("k", positive=True)
    s = sp.Symbol("s")
    m = FDIModel.from_tf(sp.Matrix([k / (s + 1)]), sp.Matrix([1 / (s + 2)]), sp.Matrix([[1, 1]]), s)
    assert achievable_specs(m).shape == (0, 2)
    assert achievable_specs(m, method="enumerate").shape == (0, 2)


def test_unknown_method_is_refused():
    with pytest.raises(ValueError, match="method 'brute'"):
        achievable_specs(random_model(1), method="brute")


def test_coinciding_faults_are_never_separated():
    """Two faults entering the same way: every achievable row sees both or neither."""
    m = FDIModel.from_ss([[-1, 0], [1, -2]], [[1], [0]], None, [[1, 1, 0], [0, 0, 1]],
                         [[1, 0], [0, 1]])
    got = achievable_specs(m, None)
    assert len(got) and all(r[0] == r[1] for r in got)
    assert got.tolist() == achievable_specs(m, None, method="enumerate").tolist()
    assert np.array_equal(got, achievable_specs(m, None))  # deterministic
