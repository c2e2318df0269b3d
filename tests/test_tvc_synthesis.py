"""The built-in TVC models: the paper's Eqs. 10, 13, 16, filters 11, 14, 17
and Table 2 must come out of the general algorithm."""
import fdi_oracle
import pytest
import sympy as sp
from fdi_checks import assert_exact_decoupling, assert_proper_stable, assert_signature, assert_unit_dc

from codegen import achievable_specs, decision_table, synthesize
from codegen.apps.fly_safe import FLY_SAFE_NAMES, FLY_SAFE_SPECS, P, builtin_model, fly_safe_banks
from codegen.config import load_config

CONFIG = load_config()


@pytest.fixture(scope="module")
def banks():
    return fly_safe_banks(CONFIG)


def rows(a):
    return {tuple(r) for r in a.tolist()}


def test_power_stage_specs_reproduce_eq10():
    m = builtin_model("power-stage", CONFIG, "pitch")
    assert rows(achievable_specs(m)) == {(1, 0), (0, 1), (1, 1)}


def test_mechanical_specs_reproduce_eq13():
    m = builtin_model("mechanical", CONFIG, "pitch")
    expected = {(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0), (0, 1, 1), (1, 0, 1), (1, 1, 1)}
    assert rows(achievable_specs(m)) == expected


def test_eq15_specs_reproduce_eq16_and_agree_with_oracle():
    m = builtin_model("mechanical-eq15", CONFIG, "pitch")
    got = rows(achievable_specs(m))
    assert got == {(0, 1, 1), (1, 1, 1)}
    assert got == fdi_oracle.achievable(m)


def test_eq15_weak_specs_include_the_transient_rows():
    """[1,1,0] and [1,0,1] exist only weakly: the derivative filter has a DC zero."""
    m = builtin_model("mechanical-eq15", CONFIG, "pitch")
    weak = rows(achievable_specs(m, freqs=None))
    assert {(1, 1, 0), (1, 0, 1)} <= weak and (1, 0, 0) not in weak


@pytest.mark.parametrize("name", list(FLY_SAFE_SPECS))
@pytest.mark.parametrize("axis", ["pitch", "yaw"])
def test_fly_safe_filters_decouple_exactly(banks, name, axis):
    m = builtin_model(name, CONFIG, axis)
    bank = synthesize(m, FLY_SAFE_SPECS[name], names=FLY_SAFE_NAMES[name])
    assert_signature(bank, FLY_SAFE_SPECS[name])
    for f in bank:
        assert_exact_decoupling(f)
        assert_proper_stable(f)
        assert_unit_dc(f)


def test_least_orders_match_the_paper_and_the_oracle(banks):
    orders = {f.name: f.order for kind in banks["pitch"].values() for f in kind}
    assert orders == {"r1_PS": 2, "r2_PS": 0, "r2_MA": 2, "r3_MA": 0, "r1p_MA": 2}
    for f in (f for kind in banks["pitch"].values() for f in kind):
        assert fdi_oracle.min_degree(f.model, f.spec) == f.order, f.name


def test_power_stage_filter_has_eq2_structure(banks):
    """Eq. 11: r1 uses i_meas_2 and i_ref with the closed-loop poles of Eq. 2
    (the sign of R_m fixed), r2 = i_meas_1 - i_meas_2."""
    r1, r2 = banks["pitch"]["power_stage"]
    L, R, Kp, Ki = (P[n] for n in ("L_m", "R_m", "K_p", "K_i"))
    s = r1.s
    den = sp.Poly(r1.denominator, s).as_expr()
    assert sp.simplify(den - (L * s**2 + (R + Kp) * s + Ki) / L) == 0
    assert r1.used_inputs == ("i_meas_2", "i_ref")
    assert sp.simplify(r1.Q[2] + (Kp * s + Ki) / (L * s**2 + (R + Kp) * s + Ki)) == 0
    assert r2.order == 0 and [sp.Poly(n, s).as_expr() for n in r2.numerators] == [1, -1, 0]


def test_mechanical_filters_have_eq14_eq17_structure(banks):
    r2, r3, r1p = banks["pitch"]["mechanical"]
    Je, be, La, ds, ks, ke, Lg = (P[n] for n in ("J_e", "b_e", "L_a", "d_s", "k_s", "k_e", "L_g"))
    s = r2.s
    nozzle = (Je * s**2 + (be + La**2 * ds) * s + ke + La**2 * ks) / Je
    for f in (r2, r1p):
        assert sp.simplify(sp.Poly(f.denominator, s).as_expr() - nozzle) == 0
    assert r2.used_inputs == ("theta", "beta")
    assert r1p.used_inputs == ("beta", "y_a")
    assert r3.used_inputs == ("theta", "y_a")
    assert sp.simplify(r3.Q[1] + Lg) == 0 and r3.Q[3] == 1
    # i_ref has no effect on any mechanical residual (the paper's remark on Eq. 14)
    assert all(sp.simplify(f.Q[-1]) == 0 for f in (r2, r3, r1p))


def test_coefficients_are_closed_form_in_the_parameters(banks):
    r2 = banks["pitch"]["mechanical"][0]
    c = r2.coefficients
    assert c["a_0"].free_symbols == {P["L_a"], P["k_s"], P["k_e"], P["J_e"]}
    # the two axes share the expressions but not the values
    yaw = banks["yaw"]["mechanical"][0]
    assert sp.simplify(yaw.coefficients["a_0"] - c["a_0"]) == 0
    assert (yaw.numeric()[1] != r2.numeric()[1]).any()


def test_decision_table_reproduces_table2(banks):
    table = decision_table(banks["pitch"]["mechanical"])
    assert table.residuals == ("r2_MA", "r3_MA", "r1p_MA")
    got = {f.split(" ")[0]: tuple(int(x) for x in r) for f, r in zip(table.faults, table.entries)}
    assert got == {"theta": (1, 1, 0), "beta": (1, 0, 1), "y_a": (0, 1, 1)}
    assert table.isolation == "weak"
    assert any("one fault at a time" in n for n in table.notes)
    assert table.isolate([1, 1, 0]) == "theta"
    assert table.isolate([1, 1, 1]) is None


def test_power_stage_decision_table_is_strong_and_flags_the_truth_sensor(banks):
    table = decision_table(banks["pitch"]["power_stage"])
    got = {f.split(" ")[0]: tuple(int(x) for x in r) for f, r in zip(table.faults, table.entries)}
    assert got == {"i_meas_1": (0, 1), "i_meas_2": (1, 1), "f1_PS": (1, 0)}
    assert table.isolation == "strong"
    assert any("i_meas_2" in n and "healthy" in n for n in table.notes)


def test_derivative_filter_comes_from_the_configuration():
    m = builtin_model("mechanical", CONFIG, "pitch")
    vals = {str(k): v.value for k, v in m.parameters.items()}
    import math
    assert float(vals["w_d"]) == pytest.approx(2 * math.pi * CONFIG.preprocessing.encoder_derivative_lowpass_hz)
    assert float(vals["q_d"]) == pytest.approx(CONFIG.preprocessing.encoder_derivative_lowpass_q)
