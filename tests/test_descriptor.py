"""Descriptor (``E x' = A x + B v``, E singular) and improper models.

Published cases: FaultDetectionTools.jl ``test/test_efdsyn.jl`` ("Example
with solvable strong synthesis (frequencies are also zeros)", Gf = [s;
s^2 + 4], FDfreq = [0, 2], expected ``fdisspec(Rf, [0, 2]) == [1]``) and
Varga, *Solving Fault Diagnosis Problems* (2017), Example 5.3 (efdsyn with
sdeg = -3: a first-order filter with its pole at -3 and structure [1 1]),
here entered as descriptor realisations. The numbers are copied from
there; the checks are ours, with the independent transfer-matrix oracle
(tests/fdi_oracle.py, which inverts ``sE - A`` itself) confirming the least
order of every filter and tests/fdi_checks.py decoupling and stability.
"""
import itertools
import json
import random
import textwrap

import numpy as np
import pytest
import sympy as sp

import fdi_oracle
from fdi_checks import assert_exact_decoupling, assert_proper_stable, assert_signature
from tvcfdi.main import main as cli_main
from codegen.fdi.analysis import achievable_specs, detectability_report
from codegen.fdi.approximate import afd_synthesize
from codegen.fdi.model import FDIModel, ModelError
from codegen.fdi.model_file import load_model_file
from codegen.fdi.model_matching import emm_synthesize
from codegen.fdi.simulation import numeric_state_space
from codegen.fdi.synthesis import SynthesisError, synthesize

s = sp.Symbol("s")


def wrap_as_descriptor(A, B, C, D, seed=0, **kwargs):
    """A descriptor model with the same transfer matrix as (A, B, C, D):
    states [x; z] with the algebraic equations 0 = C x + D v - z and y = z,
    mixed by seeded random invertible integer matrices on both sides (so E
    is a full singular matrix, not a diagonal one)."""
    A, B, C, D = (sp.Matrix(M) for M in (A, B, C, D))
    n, p = A.shape[0], C.shape[0]
    E = sp.diag(sp.eye(n), sp.zeros(p, p))
    Ad = sp.Matrix(sp.BlockMatrix([[A, sp.zeros(n, p)], [C, -sp.eye(p)]]))
    Bd = B.col_join(D)
    Cd = sp.zeros(p, n).row_join(sp.eye(p))
    U, V = _unimodular(n + p, seed), _unimodular(n + p, seed + 1)
    return _split(U * E * V, U * Ad * V, U * Bd, Cd * V, sp.zeros(p, B.shape[1]), **kwargs)


def _unimodular(k, seed):
    rng = random.Random(seed)
    L = sp.Matrix(k, k, lambda i, j: 1 if i == j else (rng.randint(-2, 2) if i > j else 0))
    R = sp.Matrix(k, k, lambda i, j: 1 if i == j else (rng.randint(-2, 2) if i < j else 0))
    return L * R


def _split(E, A, B, C, D, mu=0, md=0):
    cols = lambda M, a, b: M[:, a:b] if b > a else None
    return FDIModel.from_ss(A, cols(B, 0, mu), cols(B, mu, mu + md), B[:, mu + md:], C,
                            cols(D, 0, mu), cols(D, mu, mu + md), D[:, mu + md:], E=E)


def check_bank(model, spec, freqs=(0,), **kwargs):
    """Synthesise, then: decoupling, proper and stable, signature, and the
    oracle's least order for every row."""
    bank = synthesize(model, spec, freqs=freqs, **kwargs)
    for filt in bank:
        assert_exact_decoupling(filt)
        assert_proper_stable(filt)
        assert filt.order == fdi_oracle.min_degree(model, filt.spec, freqs), filt.name
    if freqs == (0,):
        assert_signature(bank, spec)
    return bank


def strong_at(filt, freqs):
    """|Rf_j(i w)| > 0 at every frequency for every detected fault."""
    subs = {sym: v for sym, v in zip(filt.model.symbols, filt.model.generic_values())}
    return all(abs(complex(sp.N(filt.Rf[j].subs(subs).subs(s, sp.I * w)))) > 1e-12
               for j, x in enumerate(filt.spec) if x for w in freqs)


# ------------------------------------------------------------------ published cases
def gf_polynomial_descriptor():
    """Gf = [s; s^2 + 4] (FaultDetectionTools.jl test_efdsyn.jl) as a
    nilpotent descriptor: x3' = x2, x2' = x1 in E x' = A x form
    (E nilpotent), 0 = x3 - f; y = [x2; x1 + 4 x3]."""
    E = [[0, 1, 0], [0, 0, 1], [0, 0, 0]]
    A = sp.eye(3)
    return FDIModel.from_ss(A, None, None, [[0], [0], [-1]], [[0, 1, 0], [1, 0, 4]], E=E)


def test_polynomial_gf_descriptor_holds_the_exact_improper_transfer_matrix():
    m = gf_polynomial_descriptor()
    assert m.Gf.applyfunc(sp.expand) == sp.Matrix([s, s**2 + 4])
    assert not m.is_proper and m.ss[0].shape == (0, 0)
    assert m.descriptor is not None


@pytest.mark.parametrize("build", ["descriptor", "tf"])
def test_fdt_polynomial_gf_strong_at_0_and_2(build):
    """FDT: efdsyn(sysf; FDfreq = [0, 2]) gives fdisspec(Rf, [0, 2]) == [1]:
    strong at both frequencies, although each entry of Gf alone vanishes at one."""
    m = gf_polynomial_descriptor() if build == "descriptor" else \
        FDIModel.from_tf(None, None, sp.Matrix([s, s**2 + 4]), s)
    bank = check_bank(m, [[1]], freqs=(0, 2))
    filt = bank[0]
    assert strong_at(filt, (0, 2))
    # proper filter AND proper internal form although Gf is improper
    num, den = filt.numeric()
    assert all(len(n) <= len(den) for n in num)
    assert len(filt.fault_numerators[0]) <= len(filt.denominator)
    # a static filter cannot do it (Rf = Q Gf would be improper), order 1 can
    assert filt.order == 1


def ex5_3_state_space():
    """Varga (2017) Example 5.3: Gu = [(s+1)/(s+2); (s+2)/(s+3)],
    Gd = [(s-1)/(s+2); 0], Gf = [Gu [0; 1]], realised by the tf model."""
    Gu = sp.Matrix([(s + 1) / (s + 2), (s + 2) / (s + 3)])
    Gd = sp.Matrix([(s - 1) / (s + 2), 0])
    tf = FDIModel.from_tf(Gu, Gd, Gu.row_join(sp.Matrix([0, 1])), s)
    return tf, tf.ss


@pytest.mark.parametrize("seed", [0, 3])
def test_varga_example_5_3_as_a_descriptor(seed):
    """Book: a first-order filter, pole -3 (sdeg = -3), structure [1 1]."""
    tf, (A, B, C, D) = ex5_3_state_space()
    m = wrap_as_descriptor(A, B, C, D, seed=seed, mu=1, md=1)
    assert not m.descriptor[0].det() and m.is_proper
    assert (m.G - tf.G).applyfunc(sp.cancel) == sp.zeros(2, 4)
    bank = check_bank(m, [[1, 1]], poles=[-3])
    assert bank[0].order == 1
    assert np.allclose(np.roots(bank[0].numeric()[1]), [-3])
    assert achievable_specs(m).tolist() == achievable_specs(tf).tolist()


# ------------------------------------------------------------------ improper blocks
def test_improper_gu_gets_a_proper_stable_filter_of_least_order():
    """y1 = s u + f1 (a rate measured of a commanded position), y2 = u/(s+1) + f2:
    the control must be decoupled through the differentiator."""
    Gu = sp.Matrix([s, 1 / (s + 1)])
    m = FDIModel.from_tf(Gu, None, sp.eye(2), s)
    assert not m.is_proper
    for row in ([1, 1], [1, 0], [0, 1]):
        check_bank(m, [row])
    assert {tuple(r) for r in achievable_specs(m).tolist()} == fdi_oracle.achievable(m)


def random_descriptor(seed):
    """A random small descriptor with a proper part (order 1-2) and a
    nilpotent part (index 2 or 3): E = diag(I, N), A = diag(A1, I), mixed."""
    rng = random.Random(seed)
    n1, k = rng.randint(1, 2), rng.randint(2, 3)
    p, mu, md, mf = rng.randint(2, 3), rng.randint(0, 1), seed % 2, 2
    m = mu + md + mf
    r = lambda: sp.Integer(rng.randint(-3, 3))
    A1 = sp.Matrix(n1, n1, lambda i, j: -rng.randint(1, 4) if i == j else r())
    N = sp.Matrix(k, k, lambda i, j: 1 if j == i + 1 else 0)
    E = sp.diag(sp.eye(n1), N)
    A = sp.diag(A1, sp.eye(k))
    B = sp.Matrix(n1 + k, m, lambda i, j: r())
    C = sp.Matrix(p, n1 + k, lambda i, j: r())
    D = sp.Matrix(p, m, lambda i, j: r())
    U, V = _unimodular(n1 + k, seed), _unimodular(n1 + k, seed + 7)
    return _split(U * E * V, U * A * V, U * B, C * V, D, mu=mu, md=md)


@pytest.mark.parametrize("seed", range(6))
def test_random_descriptors_agree_with_the_oracle(seed):
    """Every achievable row (closure and enumeration agree with the oracle)
    gets a filter of the oracle's least order, exactly decoupling."""
    m = random_descriptor(seed)
    rows = achievable_specs(m)
    assert rows.tolist() == achievable_specs(m, method="enumerate").tolist()
    assert {tuple(r) for r in rows} == fdi_oracle.achievable(m)
    for row in rows.tolist():
        check_bank(m, [row])
    for row in itertools.product((0, 1), repeat=m.mf):
        if any(row) and list(row) not in rows.tolist():
            with pytest.raises(SynthesisError, match="cannot detect"):
                synthesize(m, [list(row)])


# ------------------------------------------------------------------ bad pencils
def test_a_pencil_that_is_not_regular_is_refused():
    # x1' = u, 0 = x1 - x1 ... the algebraic row repeats nothing: det(sE - A) = 0
    with pytest.raises(ModelError, match="pencil A - sE is not regular"):
        FDIModel.from_ss([[0, 0], [0, 0]], [[1], [0]], None, [[0], [1]], [[1, 0]], E=[[1, 0], [0, 0]])
    # two algebraic equations that say the same thing
    with pytest.raises(ModelError, match="not regular"):
        FDIModel.from_ss([[-1, 0, 0], [1, -1, 0], [2, -2, 0]], None, None, [[1], [0], [0]],
                         [[0, 1, 0]], E=sp.diag(1, 0, 0))


def test_a_pencil_singular_at_the_parameter_values_is_refused():
    k = sp.Symbol("k")
    with pytest.raises(ModelError, match="not regular at the parameter values"):
        FDIModel.from_ss([[-1, 0], [1, k]], None, None, [[1], [0]], [[0, 1]], E=[[1, 0], [0, 0]],
                         parameters={"k": 0})
    ok = FDIModel.from_ss([[-1, 0], [1, k]], None, None, [[1], [0]], [[0, 1]],
                          E=[[1, 0], [0, 0]], parameters={"k": 2})
    assert sp.cancel(ok.G[0, 0] + 1 / (k * (s + 1))) == 0  # closed form in k


def test_identity_e_is_the_plain_state_space():
    plain = FDIModel.from_ss([[-1]], [[1]], None, [[1]], [[1]])
    same = FDIModel.from_ss([[-1]], [[1]], None, [[1]], [[1]], E=[[1]])
    assert same.ss == plain.ss and same.descriptor is None


def test_improper_noise_and_unsupported_designs_are_refused():
    with pytest.raises(ModelError, match="noise input"):
        FDIModel.from_ss([[1, 0], [0, 1]], None, None, [[0], [-1]], [[1, 0]], E=[[0, 1], [0, 0]],
                         Bw=[[0], [-1]], Dw=[[0]])
    m = FDIModel.from_tf(sp.Matrix([s, 1 / (s + 1)]), None, sp.eye(2), s,
                         Gw=sp.Matrix([1 / (s + 2), 0]))
    with pytest.raises(SynthesisError, match="needs a proper plant"):
        afd_synthesize(m, [[1, 1]])
    with pytest.raises(SynthesisError, match="needs a proper plant"):
        emm_synthesize(m, sp.eye(2))
    with pytest.raises(ModelError, match="improper.*no state-space realisation"):
        numeric_state_space(m)


# ------------------------------------------------------------------ model file, CLI
RIGID = "examples/models/rigid_link.toml"


def test_rigid_link_file_is_a_descriptor_with_closed_form_filters():
    m = load_model_file(RIGID)
    assert m.descriptor is not None and m.is_proper
    E = m.descriptor[0]
    assert E == sp.diag(1, 1, 1, 1, 0)
    spec = [[1, 1, 0], [1, 0, 1], [0, 1, 1]]
    bank = check_bank(m, spec)
    assert [f.order for f in bank] == [2, 2, 0]
    sym = {str(k): k for k in m.parameters}
    L_a, L_g = sym["L_a"], sym["L_g"]
    static = bank[2]
    assert sp.simplify(static.numerators[1][0] / static.numerators[0][0] + L_a / L_g) == 0
    assert "f_theta and f_beta" not in detectability_report(m)


def write(tmp_path, text, name="m.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


ALGEBRAIC = """
[model]
name = "circuit"
description = "RL branch feeding a resistor divider: the divider node is algebraic"

[parameters]
R1 = { value = 2.0 }
R2 = { value = 3.0 }
L = { value = 0.5 }

[states]
i = { unit = "A", derivative = "(u - R1*i - v + f_act)/L" }
v = { unit = "V", algebraic = "R2*i - v" }

[controls]
u = { unit = "V" }

[faults]
f_act = { unit = "V" }
f_v = { unit = "V" }

[outputs]
i_m = { unit = "A", equation = "i" }
v_m = { unit = "V", equation = "v + f_v" }
"""


def test_algebraic_states_in_a_model_file(tmp_path):
    m = load_model_file(write(tmp_path, ALGEBRAIC))
    sym = {str(k): k for k in m.parameters}
    R1, R2, L = sym["R1"], sym["R2"], sym["L"]
    expected = 1 / (L * s + R1 + R2)
    assert sp.cancel(m.Gu[0, 0] - expected) == 0 and sp.cancel(m.Gu[1, 0] - R2 * expected) == 0
    assert m.is_proper and m.descriptor[0] == sp.diag(1, 0)
    check_bank(m, [[1, 0], [0, 1], [1, 1]])


def test_cli_refuses_a_singular_pencil_with_exit_2(tmp_path, capsys):
    bad = ALGEBRAIC.replace('algebraic = "R2*i - v"', 'algebraic = "0*v"')
    path = write(tmp_path, bad)
    code = cli_main(["analyze", str(path)])
    err = capsys.readouterr().err
    assert code == 2 and "not regular" in err and "Traceback" not in err and str(path) in err


IMPROPER_TF = """
[model]
name = "rate_sensor"
description = "a commanded position seen by a rate sensor (a differentiator) and a lagged position sensor"

[controls]
u = { unit = "rad" }

[faults]
f1 = { unit = "rad/s" }
f2 = { unit = "rad" }

[outputs]
rate = { unit = "rad/s", equation = "s*u + f1" }
pos = { unit = "rad", equation = "u/(0.05*s + 1) + f2" }
"""


def test_improper_model_synthesises_and_generate_refuses_it(tmp_path, capsys):
    path = write(tmp_path, IMPROPER_TF)
    assert cli_main(["synthesize", str(path), "--spec", json.dumps([[1, 0], [0, 1]])]) == 0
    out = capsys.readouterr().out
    assert "order 1" in out
    code = cli_main(["generate", "--model", str(path), "--spec", "[[1,0],[0,1]]",
                     "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and "improper" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_descriptor_with_noise_matches_its_transfer_matrix_model():
    """Varga (2017) Example 5.5's plant (Gu, Gf, Gw = [1/(s+2); 0]) entered
    once as transfer matrices and once as a descriptor (algebraic outputs):
    the same Gw, and the approximate synthesis finds the same gap."""
    from codegen.fdi.analysis import performance
    from codegen.fdi.realisation import controllable_realisation
    Gu = sp.Matrix([(s + 1) / (s + 2), (s + 2) / (s + 3)])
    Gf = sp.Matrix([[(s + 1) / (s + 2), 0], [0, 1]])
    Gw = sp.Matrix([1 / (s + 2), 0])
    tf = FDIModel.from_tf(Gu, None, Gf, s, Gw=Gw)
    A, B, C, D = controllable_realisation(Gu.row_join(Gf).row_join(Gw), s)
    n, p = A.shape[0], 2
    E = sp.diag(sp.eye(n), sp.zeros(p, p))
    Ad = sp.Matrix(sp.BlockMatrix([[A, sp.zeros(n, p)], [C, -sp.eye(p)]]))
    Bd, Cd = B.col_join(D), sp.zeros(p, n).row_join(sp.eye(p))
    m = FDIModel.from_ss(Ad, Bd[:, :1], None, Bd[:, 1:3], Cd, None, None, sp.zeros(2, 2), E=E,
                         Bw=Bd[:, 3:], Dw=sp.zeros(2, 1))
    assert (m.Gw - tf.Gw).applyfunc(sp.cancel) == sp.zeros(2, 1)
    assert (m.G - tf.G).applyfunc(sp.cancel) == sp.zeros(2, 3)
    gaps = [performance(afd_synthesize(model, [[1, 1]]), None)[0].gap for model in (m, tf)]
    assert gaps[0] == pytest.approx(gaps[1], rel=1e-9) and np.isfinite(gaps[0])


def test_varga_example_5_2_as_a_descriptor_has_no_solution():
    """Book Example 5.2: the EFDP for [1 1] has no solution (efdsyn errors);
    entered as a descriptor the refusal names the hidden fault."""
    Gu = sp.Matrix([(s + 1) / (s + 2), (s + 2) / (s + 3)])
    Gd = sp.Matrix([1 / (s + 2), 0])
    Gf = sp.Matrix([[(s + 1) / (s + 2), 0], [0, 1]])
    A, B, C, D = FDIModel.from_tf(Gu, Gd, Gf, s).ss
    m = wrap_as_descriptor(A, B, C, D, seed=5, mu=1, md=1)
    assert fdi_oracle.min_degree(m, (1, 1)) is None
    with pytest.raises(SynthesisError, match="cannot detect f1"):
        synthesize(m, [[1, 1]])
    assert {tuple(r) for r in achievable_specs(m).tolist()} == fdi_oracle.achievable(m) == {(0, 1)}
