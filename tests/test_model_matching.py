"""Exact model matching (codegen.fdi.model_matching): Q [Gu Gd Gf; I 0 0] =
[0 0 Mr], proper, stable, least order; SynthesisError when impossible.
Book examples (Varga 2017, Examples 5.12 and 5.13, as in FaultDetectionTools.jl
Examples/Ex5_12.jl, Ex5_13.jl); every check here is ours."""
import random

import numpy as np
import pytest
import sympy as sp

from codegen import FDIModel, SynthesisError, synthesize
from codegen.fdi.model_matching import amm_synthesize, emm_synthesize, matching_distance
from fdi_checks import assert_proper_stable, numeric_subs

s = sp.Symbol("s")


def assert_matches(filt, row):
    """Rf = Mr row and u, d decoupled, exactly (transfer matrices at the values)."""
    m = filt.model
    subs = numeric_subs(m)
    G = m.G.subs(subs)
    Q = filt.Q
    Qy, Qu = Q[:, :m.p], Q[:, m.p:]
    if m.mu:
        assert all(sp.cancel(e) == 0 for e in Qy * G[:, :m.mu] + Qu)
    if m.md:
        assert all(sp.cancel(e) == 0 for e in Qy * G[:, m.mu:m.mu + m.md])
    Rf = Qy * G[:, m.mu + m.md:]
    assert all(sp.cancel(a - sp.sympify(b)) == 0 for a, b in zip(Rf, row)), (Rf, row)
    assert all(sp.cancel(a - b) == 0 for a, b in zip(filt.Rf, Rf))
    assert_proper_stable(filt)


def test_example_5_12_triplex_sensors():
    """Example 5.12: Gu = 1 gu, Gd = 1 gd (triplex sensor redundancy), Gf = I,
    Mr = [[0 1 -1], [-1 0 1], [1 -1 0]]: the solution is Q = [Mr 0], order 0
    (unique: Qy Gf = Mr fixes Qy, and Mr 1 = 0 makes Qu = 0)."""
    rng = random.Random(7)
    r = lambda: sp.Rational(rng.randint(1, 9), rng.randint(1, 4))
    gu = (r() * s + r()) / (s**2 + 3 * s + r())
    gd = r() / (s + 2)
    ones = sp.ones(3, 1)
    m = FDIModel.from_tf(ones * gu, ones * gd, sp.eye(3), s)
    Mr = sp.Matrix([[0, 1, -1], [-1, 0, 1], [1, -1, 0]])
    bank = emm_synthesize(m, Mr)
    for i, f in enumerate(bank):
        assert f.order == 0 and f.method == "model-matching" and not f.closed_form
        assert list(f.Q) == list(Mr[i, :]) + [0]
        assert_matches(f, Mr[i, :])
    assert matching_distance(bank, Mr) == [0, 0, 0]


def ex5_13():
    """Example 5.13: Gu = Gf as printed (zeros at infinity and at the origin)."""
    G = sp.Matrix([[s / (s**2 + 3 * s + 2), 1 / (s + 2)], [s / (s + 1), 0], [0, 1 / (s + 2)]])
    return FDIModel.from_tf(G, None, G, s)


def test_example_5_13_needs_the_plant_zeros():
    """Example 5.13: Mr = I has no proper stable solution (the book updates Mr
    by a factor M); a reference that keeps the zero at the origin and rolls
    off at infinity is matched exactly with first-order filters."""
    m = ex5_13()
    with pytest.raises(SynthesisError, match=r"Mr row 0 .*at s = 0"):
        emm_synthesize(m, sp.eye(2))
    with pytest.raises(SynthesisError, match="Mr row 0 = \\[0, 1\\].*no proper filter"):
        emm_synthesize(m, [[0, 1]])
    Mr = sp.Matrix([[s / (s + 1), 0], [0, 3 / (s + 3)]])
    bank = emm_synthesize(m, Mr)
    assert [f.order for f in bank] == [1, 1]
    for i, f in enumerate(bank):
        assert_matches(f, Mr[i, :])
    assert matching_distance(bank, Mr) == pytest.approx([0, 0], abs=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_reference_from_an_exact_filter_is_matched_at_least_order(seed):
    """Mr = Rf of an exact-synthesis filter is achievable: matched exactly,
    with no more states than that filter."""
    rng = random.Random(seed)
    R = lambda: sp.Rational(rng.randint(-9, 9), rng.randint(1, 5))
    n = 3
    A = sp.Matrix(n, n, lambda i, j: R()) - 6 * sp.eye(n)
    M = lambda r, c: sp.Matrix(r, c, lambda i, j: R())
    m = FDIModel.from_ss(A, M(n, 1), M(n, 1), M(n, 2), M(3, n), Df=M(3, 2))
    exact = synthesize(m, [[1, 0], [1, 1]], freqs=None)
    Mr = sp.Matrix([list(f.Rf) for f in exact])
    bank = emm_synthesize(m, Mr, poles=[-2, -3, -4, -5])
    for f, e, i in zip(bank, exact, range(2)):
        assert_matches(f, Mr[i, :])
        assert f.order <= e.order


def test_noise_counts_in_the_distance():
    Gw = sp.Matrix([[1 / (s + 2)]])
    m = FDIModel.from_tf(sp.Matrix([1 / (s + 1)]), None, sp.Matrix([[1 / (s + 1)]]), s, Gw=Gw)
    Mr = [[1 / (s + 1)]]
    bank = emm_synthesize(m, Mr)
    assert_matches(bank[0], Mr[0])
    # Q = [1, -1]: Rw = 1/(s+2), peak 1/2 at DC
    assert matching_distance(bank, Mr) == pytest.approx([0.5])


@pytest.mark.parametrize("Mr, words", [
    ([[1, 0, 0]], "one column per fault"),
    ([[1 / (s - 1), 0]], "not stable"),
    ([[1 / ((s + 1) * (s**2 + 1)), 0]], "not stable"),    # float roots: real parts -7.8e-16, was accepted
    ([[s, 0]], "not proper"),
    ([[0, 0]], "row 0 is zero"),
    ([[sp.Symbol("q"), 0]], "not parameters"),
])
def test_bad_references(Mr, words):
    with pytest.raises(SynthesisError, match=words):
        emm_synthesize(ex5_13(), Mr)


EX513 = '''
[model]
name = "ex513"
[controls]
u1 = {}
u2 = {}
[faults]
f1 = {}
f2 = {}
[outputs]
y1 = { equation = "s/(s^2+3*s+2)*(u1 + f1) + (u2 + f2)/(s+2)" }
y2 = { equation = "s/(s+1)*(u1 + f1)" }
y3 = { equation = "(u2 + f2)/(s+2)" }
'''


def test_cli_reference(tmp_path, capsys):
    import json

    from tvcfdi.main import main

    path = tmp_path / "ex513.toml"
    path.write_text(EX513)
    assert main(["synthesize", str(path), "--reference", '[["s/(s+1)", 0], [0, "3/(s+3)"]]',
                 "--json"]) == 0
    (bank,) = json.loads(capsys.readouterr().out).values()
    assert [f["distance"] for f in bank["filters"]] == [0, 0]
    assert [f["method"] for f in bank["filters"]] == ["model-matching"] * 2
    assert bank["filters"][1]["Rf"] == ["0", "3/(s + 3)"]
    for argv, words in ((["--reference", "[[1, 0]]"], "at s = 0"),
                        (["--reference", '[["1/(", 0]]'], "row 0 entry 0: cannot parse"),
                        (["--reference", "[[1, 0]]", "--spec", "[[1, 0]]"], "no --spec"),
                        (["--reference", "{}"], "expected a list of rows")):
        code = main(["synthesize", str(path)] + argv)
        err = capsys.readouterr().err
        assert code == 2 and words in err and "Traceback" not in err, (argv, err)


# ------------------------------------------------------- approximate matching
def test_amm_noise_trade_off_reaches_the_lower_bound():
    """y = (u + f)/(s+1) + w/(s+2), Mr = 1/(s+1): any decoupling filter has
    Rf = c(s)/(s+1), Rw = c(s)/(s+2), so at DC the distance is at least
    min_c sqrt((c-1)^2 + c^2/4) = 1/sqrt(5) (c = 4/5); the exact match (c = 1)
    has 1/2."""
    m = FDIModel.from_tf(sp.Matrix([1 / (s + 1)]), None, sp.Matrix([[1 / (s + 1)]]), s,
                         Gw=sp.Matrix([[1 / (s + 2)]]))
    Mr = [[1 / (s + 1)]]
    assert matching_distance(emm_synthesize(m, Mr), Mr) == pytest.approx([0.5])
    bank = amm_synthesize(m, Mr)
    assert bank[0].method == "approximate-model-matching" and not bank[0].closed_form
    assert matching_distance(bank, Mr) == pytest.approx([1 / np.sqrt(5)], rel=1e-6)
    assert_proper_stable(bank[0])


def test_amm_example_5_13_identity_reference():
    """Example 5.13 with Mr = I (no exact solution): every decoupling filter
    has Rf_1(0) = 0 (f1 enters with u1 through a zero at s = 0) and Rf_2(inf)
    = 0 (f2 only through strictly proper channels), so each row's distance
    is at least 1; the approximate filters attain 1, first order, with u
    decoupled exactly."""
    m = ex5_13()
    bank = amm_synthesize(m, sp.eye(2))
    assert matching_distance(bank, sp.eye(2)) == pytest.approx([1, 1], rel=1e-6)
    subs = numeric_subs(m)
    for f in bank:
        assert f.order == 1
        assert all(sp.cancel(e) == 0 for e in f.Q[:, :m.p] * m.Gu.subs(subs) + f.Q[:, m.p:])
        assert_proper_stable(f)


def test_amm_keeps_an_exact_match():
    m = ex5_13()
    Mr = sp.Matrix([[s / (s + 1), 0], [0, 3 / (s + 3)]])
    bank = amm_synthesize(m, Mr)
    assert matching_distance(bank, Mr) == pytest.approx([0, 0], abs=1e-12)
    assert [f.method for f in bank] == ["model-matching"] * 2

