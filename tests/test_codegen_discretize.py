"""Discretisation: exact Tustin map, pre-warping, ZOH, frequency response
against the continuous symbolic filters, float32 rounding, and the
firmware biquads against the simulator's own filter design."""
from fractions import Fraction
from functools import lru_cache

import numpy as np
import pytest
import scipy.signal as sig
import sympy as sp

from codegen.apps.fly_safe import derivative_filter_tf, fly_safe_banks, s
from codegen.config import load_config
from codegen.discrete.discretize import (DiscretizationError, discretize_filter, discretize_row,
                                         discretize_tf, lowpass_section, rounding_report, tustin_constant,
                                         tustin_row)
from sim_harness.sim import filters as sim_filters

TS = 1e-3


@lru_cache(maxsize=None)
def pitch_filters():
    cfg = load_config()
    banks = fly_safe_banks(cfg, axes=["pitch"])["pitch"]
    return tuple(f for b in banks.values() for f in b)


def continuous_response(filt, name, w):
    """Q_k(j w) of the symbolic filter at the configured values."""
    num, den = filt.numeric()
    k = filt.inputs.index(name)
    return np.polyval(num[k], 1j * w) / np.polyval(den, 1j * w)


def test_tustin_matches_scipy_bilinear():
    num, den = [3.0, 2.0, 5.0e4], [1.0, 40.0, 2.6e4]
    b, a = tustin_row([[Fraction(c) for c in num]], [Fraction(c) for c in den], tustin_constant(TS))
    bz, az = sig.bilinear(num, den, fs=1 / TS)
    np.testing.assert_allclose([float(c) for c in b[0]], bz, rtol=1e-12)
    np.testing.assert_allclose([1.0] + [-float(c) for c in a], az, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("index", range(5))
def test_discrete_response_is_the_continuous_one_on_the_warped_axis(index):
    """Tustin: H_d(e^{jwT}) = Q(j (2/T) tan(wT/2)) exactly, for every term, up to
    0.45 fs; below 10 Hz the warping itself is under 0.5 % (tan x ~ x)."""
    filt = pitch_filters()[index]
    sec = discretize_filter(filt, TS)
    w = np.linspace(0.1, 0.45 * 2 * np.pi / TS, 400)
    warped = 2 / TS * np.tan(w * TS / 2)
    for k, name in enumerate(sec.inputs):
        hd = sec.frequency_response(k, w, TS)
        hc = continuous_response(filt, name, warped)
        np.testing.assert_allclose(hd, hc, rtol=1e-9, atol=1e-12 * np.abs(hc).max())
        low = w < 2 * np.pi * 10
        hu = continuous_response(filt, name, w[low])
        assert np.max(np.abs(hd[low] - hu) / np.abs(hu).max()) < 5e-3


def test_decoupling_survives_the_map():
    """r3_MA = y_a - L_g theta cancels y_a = L_g theta exactly; r2_MA's terms
    keep the exact DC relation between theta and beta (common denominator)."""
    r2 = discretize_filter(pitch_filters()[2], TS)
    r3 = discretize_filter(pitch_filters()[3], TS)
    assert r3.b[r3.inputs.index("y_a")][0] == 1.0
    assert r3.b[r3.inputs.index("theta")][0] == -2.1e-3
    f = pitch_filters()[2]
    num, den = f.numeric()
    dc_c = [np.polyval(num[f.inputs.index(n)], 0) / den[-1] for n in r2.inputs]
    dc_d = [sum(b) / (1 - r2.a[0] - r2.a[1]) for b in r2.b]
    np.testing.assert_allclose(dc_d, dc_c, rtol=1e-12)


def test_prewarping_makes_the_response_exact_at_the_warping_frequency():
    wp = 2 * np.pi * 26.0
    f = pitch_filters()[2]
    sec = discretize_filter(f, TS, K=tustin_constant(TS, wp))
    for k, name in enumerate(sec.inputs):
        hd = sec.frequency_response(k, [wp], TS)[0]
        hc = continuous_response(f, name, np.array([wp]))[0]
        assert abs(hd - hc) <= 1e-9 * abs(hc)
    with pytest.raises(DiscretizationError):
        tustin_constant(TS, np.pi / TS)


def test_zoh_matches_scipy_and_keeps_dc_gain():
    f = pitch_filters()[4]
    sec = discretize_filter(f, TS, method="zoh")
    num, den = f.numeric()
    for k, name in enumerate(sec.inputs):
        nz, dz, _ = sig.cont2discrete((num[f.inputs.index(name)], den), TS, method="zoh")
        np.testing.assert_allclose(np.array(sec.b[k])[:len(np.atleast_1d(nz.squeeze()))],
                                   np.atleast_1d(nz.squeeze()) / dz[0], rtol=1e-9, atol=1e-12)
        dc = sum(sec.b[k]) / (1 - sum(sec.a))
        assert dc == pytest.approx(np.polyval(num[f.inputs.index(name)], 0) / den[-1], rel=1e-9)


def test_order_above_two_and_unknown_method_are_refused():
    with pytest.raises(DiscretizationError, match="order"):
        discretize_row("x", ["u"], [[1]], [1, 3, 3, 1], TS)
    with pytest.raises(DiscretizationError, match="improper|order"):
        discretize_row("x", ["u"], [[1, 0, 0]], [1, 1], TS)
    with pytest.raises(DiscretizationError, match="method"):
        discretize_row("x", ["u"], [[1]], [1, 1], TS, method="euler")


def test_lowpass_equals_the_simulator_firmware_biquad():
    """Our 50 Hz prefilter (Tustin pre-warped at wc) is the RBJ low-pass the
    simulator's firmware model designs independently."""
    cfg = load_config()
    pre = cfg.preprocessing
    sec = lowpass_section("lp", "x", pre.analog_lowpass_hz, pre.analog_lowpass_q, TS)
    b, a = sim_filters.lowpass_biquad(pre.analog_lowpass_hz, pre.analog_lowpass_q, 1 / TS)
    np.testing.assert_allclose(sec.b[0], b, rtol=1e-12)
    np.testing.assert_allclose(sec.a, sim_filters.cmsis_coefficients(b, a)[3:], rtol=1e-12)


def test_derivative_filter_is_eq12_on_the_warped_axis():
    cfg = load_config()
    pre = cfg.preprocessing
    w_d, q_d = sp.symbols("w_d q_d", positive=True)
    subs = {w_d: sp.Rational(repr(2 * np.pi * pre.encoder_derivative_lowpass_hz)),
            q_d: sp.Rational(repr(pre.encoder_derivative_lowpass_q))}
    sec = discretize_tf("theta_dot_f", "theta", derivative_filter_tf(w_d, q_d), s, subs, TS)
    w = np.linspace(1.0, 2500.0, 200)
    wa = 2 / TS * np.tan(w * TS / 2)
    wd, q = float(subs[w_d]), float(subs[q_d])
    hc = 1j * wa * wd**2 / ((1j * wa) ** 2 + wd / q * 1j * wa + wd**2)
    np.testing.assert_allclose(sec.frequency_response(0, w, TS), hc, rtol=1e-9)


def test_float32_rounding_moves_poles_and_dc_gain_little():
    """|dz| of the poles below 1e-6 and the DC gains within 1e-5: far inside
    the thresholds' margin (float32 has 6e-8 relative precision)."""
    for f in pitch_filters():
        rep = rounding_report(discretize_filter(f, TS), TS)
        assert rep.pole_dz < 1e-6
        assert all(v < 1e-5 for v in rep.dc_gain_rel.values() if v == v)
        assert np.all(np.abs(rep.poles) < 1)
