"""Approximate FDI (codegen.fdi.approximate): exact decoupling, the largest
fault-to-noise gap, published values, bad input.

Published values are copied with their source; the checks are ours: the
gap is measured by codegen.fdi.analysis.performance and again on a dense
frequency grid, decoupling by the transfer matrices at the parameter values.
"""
import json
import random

import numpy as np
import pytest
import sympy as sp

from codegen import FDIModel, SynthesisError, synthesize
from tvcfdi.main import main
from codegen.fdi.analysis import fault_signature, performance
from codegen.fdi.approximate import afd_synthesize
from codegen.fdi.bank import FDIBank, ResidualFilter
from codegen.fdi.nullspace import ResidualKernel
from codegen.fdi.synthesis import least_degree
from fdi_checks import assert_proper_stable, numeric_subs

s = sp.Symbol("s")


def ex5_11_model():
    """Varga (2017), Examples 5.5-5.11: Gu, Gw, Gf as printed there (and in
    FaultDetectionTools.jl Examples/Ex5_11.jl)."""
    Gu = sp.Matrix([(s + 1) / (s + 2), (s + 2) / (s + 3)])
    Gw = sp.Matrix([1 / (s + 2), 0])
    Gf = sp.Matrix([[(s + 1) / (s + 2), 0], [0, 1]])
    return FDIModel.from_tf(Gu, None, Gf, s, Gw=Gw)


def gap(bank, freqs=None):
    return [p.gap for p in performance(bank, freqs)]


def grid_gap(filt, freqs=None):
    """beta / gamma of one filter on a dense grid (independent of the critical-point norms)."""
    subs = numeric_subs(filt.model)
    w = np.concatenate([[0.0], np.logspace(-4, 5, 60001)])
    resp = lambda e: np.abs(np.asarray(sp.lambdify(s, sp.sympify(e).subs(subs), "numpy")(1j * w),
                                       dtype=complex) * np.ones_like(w))
    noise = np.sqrt(sum(resp(e) ** 2 for e in filt.Rw))
    detected = [j for j, x in enumerate(filt.spec) if x]
    if freqs is None:
        beta = min(resp(filt.Rf[j]).max() for j in detected)
    else:
        f = lambda e, x: abs(complex(sp.sympify(e).subs(subs).subs(s, sp.I * x)))
        beta = min(f(filt.Rf[j], x) for j in detected for x in freqs)
    return beta / noise.max()


def assert_decoupled_at_values(filt):
    """Q [Gu Gd Gf_0; I 0 0] = 0 and Qy Gf = Rf exactly over QQ at the parameter values."""
    m = filt.model
    subs = numeric_subs(m)
    G = m.G.subs(subs)
    Q = filt.Q
    Qy, Qu = Q[:, :m.p], Q[:, m.p:]
    blocks = [Qy * G[:, :m.mu] + Qu] if m.mu else []
    blocks += [Qy * G[:, m.mu:m.mu + m.md]] if m.md else []
    blocks += [Qy * G[:, m.mu + m.md + j] for j, x in enumerate(filt.spec) if not x]
    for b in blocks:
        assert all(sp.cancel(sp.together(e)) == 0 for e in b), (filt.name, b)
    diff = Qy * G[:, m.mu + m.md:] - filt.Rf.subs(subs)
    assert all(sp.cancel(sp.together(e)) == 0 for e in diff), (filt.name, diff)


# ------------------------------------------------------------ published values
def test_example_5_11_gaps():
    """Varga (2017) Example 5.11 (FaultDetectionTools.jl Examples/Ex5_11.jl:
    ``@test fdif2ngap(R,S)[1] ≈ [3, Inf]``, poles at -3): S = I; the f2 row
    decouples the noise exactly, the f1 row attains gap 3 with its pole at -3."""
    m = ex5_11_model()
    bank = afd_synthesize(m, [[1, 0], [0, 1]], fastest_pole=3)
    assert gap(bank) == pytest.approx([3, float("inf")])
    assert bank[0].denominator == (1, 3) and not bank[0].closed_form
    assert bank[1].closed_form and bank[1].method == "approximate"
    assert fault_signature(bank).tolist() == [[1, 0], [0, 1]]
    for f in bank:
        assert_decoupled_at_values(f)
        assert_proper_stable(f)
    # the default extra pole (ten times the fastest dynamics, 3 rad/s) gives gap 30: the
    # non-standard case's gap grows with that pole, as Varga's sdeg shows
    assert gap(afd_synthesize(m, [[1, 0]])) == pytest.approx([30])


@pytest.mark.parametrize("Rf, Rw, options, expected, pole", [
    # FaultDetectionTools.jl test/test_afdsyn.jl, "tests for non-standard cases":
    # low-pass noise, sdeg = -alpha = -3: info.gap ≈ α, gpole(Q) ≈ [-α]
    ([(s + 1) / (s + 2)], 1 / (s + 2), {"fastest_pole": 3}, 3, -3),
    # high-pass noise (zero at s = 0 on the axis), sdeg = -ϵ = -0.3: info.gap ≈ 1/ϵ, gpole ≈ [-ϵ]
    ([(s + 1) / (s + 2)], s / (s + 2), {"stability_degree": sp.Rational(3, 10)}, 1 / 0.3, -0.3),
    # two faults, low-pass noise, sdeg = -3: info.gap ≈ α = 3
    ([(s + 1) / (s + 2), 1], 1 / (s + 2), {"fastest_pole": 3}, 3, -3),
])
def test_published_non_standard_cases(Rf, Rw, options, expected, pole):
    m = FDIModel.from_tf(None, None, sp.Matrix([Rf]), s, Gw=sp.Matrix([[Rw]]))
    bank = afd_synthesize(m, [[1] * len(Rf)], **options)
    assert gap(bank) == pytest.approx([expected])
    assert np.roots([float(c) for c in bank[0].denominator]) == pytest.approx([pole])
    assert grid_gap(bank[0]) == pytest.approx(expected, rel=1e-3)


# ------------------------------------------------------------- property test
def random_model(seed, mw=2):
    rng = random.Random(seed)
    R = lambda: sp.Rational(rng.randint(-9, 9), rng.randint(1, 5))
    n, p = 3, 3
    A = sp.Matrix(n, n, lambda i, j: R()) - 6 * sp.eye(n)
    M = lambda r, c: sp.Matrix(r, c, lambda i, j: R())
    return FDIModel.from_ss(A, M(n, 1), None, M(n, 2), M(p, n), Df=M(p, 2), Bw=M(n, mw), Dw=M(p, mw),
                            name=f"random{seed}")


def combination_filter(model, row, x, degree, den):
    """The residual ``sum_i x_i b_i / den`` on the degree-``degree`` kernel basis b."""
    detect = [j for j, v in enumerate(row) if v]
    kernel = ResidualKernel(model, detect, [j for j, v in enumerate(row) if not v], numeric=True)
    basis = kernel.basis(degree)
    vec = [[sum((xi * b[k][i] for xi, b in zip(x, basis)), sp.Integer(0)) for i in range(model.p)]
           for k in range(degree + 1)]
    vy, vu, z = kernel.residual_polynomials(vec)
    desc = lambda c: tuple(sp.Rational(str(v)) for v in reversed(c)) or (0,)
    fnums = [(0,)] * model.mf
    for j, zj in zip(detect, z):
        fnums[j] = desc(zj)
    return ResidualFilter("combination", model, tuple(row), tuple(model.filter_inputs),
                          tuple(desc(c) for c in vy + vu), tuple(den), tuple(fnums), len(den) - 1, s)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("row, freqs", [([1, 1], None), ([1, 0], (0,)), ([1, 1], (0, 2))])
def test_gap_beats_exact_and_random_combinations(seed, row, freqs):
    """The gap is at least the exact filter's and that of random kernel
    combinations (with the default and the exact filter's denominators);
    decoupling is exact, the filter stable and proper, the signature the row."""
    m = random_model(seed)
    (filt,) = afd_synthesize(m, [row], freqs=freqs)
    (achieved,) = gap(FDIBank((filt,)), freqs)
    (exact,) = synthesize(m, [row], freqs=freqs)
    assert achieved >= gap(FDIBank((exact,)), freqs)[0] * (1 - 1e-9)
    assert_decoupled_at_values(filt)
    assert_proper_stable(filt)
    assert fault_signature(FDIBank((filt,)), freqs or (0,)).tolist()[0] == (
        row if freqs else fault_signature(FDIBank((filt,)), None).tolist()[0])
    assert grid_gap(filt, freqs) == pytest.approx(achieved, rel=2e-3)
    detect = [j for j, v in enumerate(row) if v]
    kernel = ResidualKernel(m, detect, [j for j, v in enumerate(row) if not v], numeric=True)
    degree = least_degree(m, kernel, tuple(row), freqs)
    size = len(kernel.basis(degree))
    rng = random.Random(100 + seed)
    dens = [sp.Poly((s + 1) ** degree, s).all_coeffs(), exact.denominator]
    for _ in range(4):
        x = [sp.Rational(rng.choice([-1, 1]) * rng.randint(1, 30), 7) for _ in range(size)]
        for den in dens:
            other = combination_filter(m, row, x, degree, den)
            if len(den) - 1 != degree:
                continue
            assert achieved >= gap(FDIBank((other,)), freqs)[0] * (1 - 1e-9), (x, den)


def test_noise_decoupled_exactly_is_closed_form():
    """When the noise can be decoupled too the gap is infinite and the filter
    is the exact synthesis with the noise as disturbances: symbolic."""
    a = sp.Symbol("a")
    m = FDIModel.from_ss([[-a, 0], [1, -3]], [[1], [0]], None, [[1, 0], [0, 0]],
                         [[1, 0], [0, 1], [1, 1]], Df=[[0, 0], [0, 1], [0, 0]], Bw=[[0], [1]],
                         parameters={"a": 2})
    bank = afd_synthesize(m, [[1, 1]], freqs=None)
    assert gap(bank) == [float("inf")]
    assert bank[0].closed_form and any(c.has(a) for n in bank[0].numerators for c in map(sp.sympify, n))
    assert all(sp.cancel(e) == 0 for e in bank[0].Rw)


def test_parametric_model_numeric_design_is_flagged():
    """A parametric model's approximate filter holds numbers valid at the
    configured values: closed_form False, decoupling exact there."""
    k = sp.Symbol("k")
    plain = random_model(1)
    A, B, C, D = plain.ss
    A = A.copy()
    A[0, 0] = -k
    Bw, Dw = plain._noise_ss
    m = FDIModel.from_ss(A, B[:, :1], None, B[:, 1:], C, D[:, :1], None, D[:, 1:], Bw=Bw, Dw=Dw,
                         parameters={"k": -plain.ss[0][0, 0]})
    bank = afd_synthesize(m, [[1, 1]], freqs=None)
    f = bank[0]
    assert f.method == "approximate" and not f.closed_form
    assert not any(sp.sympify(c).free_symbols for n in f.numerators + (f.denominator,) for c in n)
    assert_decoupled_at_values(f)
    assert "numeric at the parameter values" in f.describe()


# ------------------------------------------------------------------ targets
def test_gap_target_least_order_or_error():
    m = ex5_11_model()
    (f,) = afd_synthesize(m, [[1, 0]], gap_target=2, fastest_pole=3)
    assert f.order == 1 and gap(FDIBank((f,)))[0] >= 2
    with pytest.raises(SynthesisError, match=r"best fault-to-noise gap up to order \d+ is 3 .*below the target 100"):
        afd_synthesize(m, [[1, 0]], gap_target=100, fastest_pole=3)
    with pytest.raises(SynthesisError, match="raise max_order"):
        afd_synthesize(m, [[1, 0]], gap_target=100, fastest_pole=3, max_order=1)


@pytest.mark.parametrize("kwargs, words", [
    ({"gap_target": -1}, "gap_target -1: expected a positive"),
    ({"gap_target": float("nan")}, "gap_target nan"),
    ({"fastest_pole": 0}, "fastest_pole 0: expected a positive"),
    ({"max_order": -2}, "max_order -2"),
    ({"freqs": [-1]}, "non-negative frequencies"),
])
def test_bad_options(kwargs, words):
    with pytest.raises(SynthesisError, match=words):
        afd_synthesize(ex5_11_model(), [[1, 0]], **kwargs)


def test_noise_entering_like_the_fault_has_no_gap():
    """Noise that reaches every decoupling residual exactly as the fault
    does (same column, or a multiple, after decoupling): SynthesisError."""
    ss = FDIModel.from_ss([[-1, 0], [0, -2]], [[1], [0]], None, [[0], [1]], [[1, 0], [0, 1]],
                          Bw=[[0], [1]])
    with pytest.raises(SynthesisError, match="fault f1 reaches every decoupling residual exactly as "
                                             "a combination of the noise inputs"):
        afd_synthesize(ss, [[1]])
    tf = FDIModel.from_tf(sp.Matrix([1 / (s + 1)]), None, sp.Matrix([[1 / (s + 2)]]), s,
                          Gw=sp.Matrix([[2 / (s + 2)]]))
    with pytest.raises(SynthesisError, match=r"weights \[0.5\]"):
        afd_synthesize(tf, [[1]])
    # an infeasible row keeps the exact synthesis' reason
    with pytest.raises(SynthesisError, match="cannot detect f1"):
        afd_synthesize(FDIModel.from_tf(None, None, sp.Matrix([[1, 1]]), s, Gw=sp.Matrix([[1]])),
                       [[1, 0]])


def test_without_noise_it_is_the_exact_synthesis():
    m = FDIModel.from_tf(sp.Matrix([1 / (s + 1)]), None, sp.Matrix([[1]]), s)
    (f,) = afd_synthesize(m, [[1]])
    (e,) = synthesize(m, [[1]])
    assert f.Q == e.Q and f.closed_form


# --------------------------------------------------------------------- CLI
NOISY = '''
[model]
name = "noisy"
[parameters]
a = { value = 2.0 }
b = { value = 5.0 }
[states]
x1 = { derivative = "-a*x1 + u + f_act + w_load" }
x2 = { derivative = "-b*x2 + x1 + w_load/2" }
[controls]
u = {}
[faults]
f_act = {}
f_sens = {}
[noise]
w_load = {}
w_meas = {}
[outputs]
y1 = { equation = "x1 + f_sens + w_meas/10" }
y2 = { equation = "x2 + w_meas/5" }
y3 = { equation = "x1 + x2" }
'''


@pytest.fixture
def noisy(tmp_path):
    path = tmp_path / "noisy.toml"
    path.write_text(NOISY)
    return path


def test_cli_synthesize_and_analyze_approximate(noisy, capsys):
    assert main(["synthesize", str(noisy), "--spec", "[[1,0]]", "--approximate", "--json"]) == 0
    (bank,) = json.loads(capsys.readouterr().out).values()
    f = bank["filters"][0]
    assert f["method"] == "approximate" and f["closed_form"] is False
    assert main(["analyze", str(noisy), "--performance", "--approximate", "--spec", "[[1,0]]",
                 "--json"]) == 0
    approx = json.loads(capsys.readouterr().out)["performance"][0]
    assert main(["analyze", str(noisy), "--performance", "--spec", "[[1,0]]", "--json"]) == 0
    exact = json.loads(capsys.readouterr().out)["performance"][0]
    assert approx["gap"] > exact["gap"] * 1.2 and exact["method"] == "exact"
    assert main(["synthesize", str(noisy), "--spec", "[[1,0]]", "--approximate"]) == 0
    out = capsys.readouterr().out
    assert "fault-to-noise gap" in out and "numeric at the parameter values" in out


@pytest.mark.parametrize("argv, words", [
    (["synthesize", "{m}", "--spec", "[[1,0]]", "--approximate", "--poles", "[-2]"], "--poles does not apply"),
    (["synthesize", "{m}", "--spec", "[[1,0]]", "--gap-target", "2"], "need --approximate"),
    (["synthesize", "{m}", "--spec", "[[1,0]]", "--approximate", "--gap-target", "1e6"], "below the target"),
    (["analyze", "{m}", "--approximate"], "need --performance"),
    (["synthesize", "{m}", "--spec", "[[1,0]]", "--weak", "--freqs", "0"], "exclude each other"),
])
def test_cli_bad_input_exits_2(noisy, capsys, argv, words):
    code = main([a.replace("{m}", str(noisy)) for a in argv])
    err = capsys.readouterr().err
    assert code == 2 and words in err and "Traceback" not in err


def test_generate_takes_the_approximate_bank(noisy, tmp_path, capsys):
    """tvcfdi generate --approximate: C bit-exact with the reference, the observed
    signature the spec."""
    out = tmp_path / "out"
    assert main(["generate", "--model", str(noisy), "--spec", "[[1,0],[0,1]]", "--approximate",
                 "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "equivalence: PASS" in text and "spec [1, 0] observed [1, 0]" in text
    # rows numeric at the parameter values: no on-target coefficient update (docs/update.md)
    assert not list(out.glob("*_update.c")) and "UPDATE_SRC =" not in (out / "Makefile").read_text()
    code = main(["generate", "--model", str(noisy), "--spec", "[[1,0]]", "--approximate",
                 "--gap-target", "1e6", "--out", str(tmp_path / "none"), "--quiet"])
    assert code == 2 and "below the target" in capsys.readouterr().err
    assert not (tmp_path / "none").exists()


def test_norms_survive_huge_exact_coefficients():
    """performance scales coefficients before squaring them: a filter whose
    numerators and denominator are all multiplied by 1e150 has the same gap."""
    (f,) = afd_synthesize(ex5_11_model(), [[1, 0]], fastest_pole=3)
    big = sp.Integer(10) ** 150
    scaled = ResidualFilter(f.name, f.model, f.spec, f.inputs,
                            tuple(tuple(c * big for c in n) for n in f.numerators),
                            tuple(c * big for c in f.denominator),
                            tuple(tuple(c * big for c in n) for n in f.fault_numerators), f.order, s)
    assert gap(FDIBank((scaled,))) == pytest.approx(gap(FDIBank((f,))))


def test_cli_noise_like_the_fault_exits_2(tmp_path, capsys):
    path = tmp_path / "alike.toml"
    path.write_text('''
[model]
name = "alike"
[states]
x = { derivative = "-x + u + f + w" }
[controls]
u = {}
[faults]
f = {}
[noise]
w = {}
[outputs]
y = { equation = "x" }
''')
    code = main(["synthesize", str(path), "--spec", "[[1]]", "--approximate"])
    err = capsys.readouterr().err
    assert code == 2 and "fault f reaches every decoupling residual exactly as a combination of " \
                         "the noise inputs (w" in err and "Traceback" not in err
