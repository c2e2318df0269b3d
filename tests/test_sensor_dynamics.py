"""Sensor-dynamics alignment (``[fdi.sensor_dynamics]``, codegen.discrete.signal_chain):
a residual that reads a lagging sensor reads its other inputs through the same
dynamics D, so that it computes D r exactly: the lag leaves no term of its own."""
from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
from scipy.signal import lfilter

from codegen.apps.fly_safe import fly_safe_banks
from codegen.config import ConfigError, load_config
from codegen.discrete.design import design_firmware
from codegen.config.fdi import parse_fdi
from sim_harness.verify.reference import run_float64

LAG, DELAY = 0.01, 0.01


def _config(dynamics):
    """The default configuration with ``dynamics`` and no input map: the map is
    static and nonlinear, so it does not commute with D (tests/test_input_maps.py)."""
    cfg = load_config()
    residuals = copy.deepcopy(cfg.raw["fdi"]["residuals"])
    for limits in residuals.values():   # the adaptive thresholds read the plain beta then, and no
        limits.pop("trim", None)        # start-up trim (an offset taken after D is not D's)
        if limits.get("adaptive", {}).get("signal") == "beta_map":
            limits["adaptive"]["signal"] = "beta"
        if "rate_signal" in limits.get("adaptive", {}):   # the encoder's own rate: there with or without D
            limits["adaptive"]["rate_signal"] = "theta"
    fdi = parse_fdi(dict(cfg.raw["fdi"], sensor_dynamics=dynamics, input_maps={}, residuals=residuals),
                    f"{cfg.path} [fdi]", cfg.sample_rate_hz)
    return dataclasses.replace(cfg, fdi=fdi)


@pytest.fixture(scope="module")
def designs():
    plain = _config({})
    lagged = _config({"beta": {"lag_s": LAG, "delay_s": DELAY}})
    banks = fly_safe_banks(plain)
    return design_firmware(plain, banks), design_firmware(lagged, banks)


def test_only_the_residuals_reading_beta_change_route(designs):
    plain, lagged = designs
    for ax_p, ax_l in zip(plain.axes, lagged.axes):
        for res, route in ax_p.chain.routes.items():
            reads_beta = any(ax_p.chain.depends_on(x) == {"beta"} for x in route)
            new = ax_l.chain.routes[res]
            if not reads_beta:
                assert new == route
                continue
            for old, sig in zip(route, new):
                assert sig == old if ax_p.chain.depends_on(old) == {"beta"} else sig == f"{old}_as_beta"
        roles = {d.name: d.role for d in ax_l.chain.derived}
        assert {n for n, r in roles.items() if r == "sensor_alignment"} == {"theta_as_beta", "y_a_lp_as_beta"}


def test_a_lagged_beta_gives_the_lagged_residual(designs):
    """Design with D on the other inputs, fed a beta lagged by D, = D applied to the
    plain design's residual on the unlagged beta (float64, up to rounding)."""
    plain, lagged = designs
    rng = np.random.default_rng(3)
    n = 3000
    x = np.cumsum(rng.standard_normal((n, len(plain.raw_inputs))), axis=0) * 1e-3
    section = next(d.section for d in lagged.axes[0].chain.derived if d.name == "theta_as_beta")
    b, a = section.b[0], np.concatenate([[1.0], -np.asarray(section.a, float)])
    xl = x.copy()
    for j, (_, name) in enumerate(plain.raw_inputs):
        if name == "beta":
            xl[:, j] = lfilter(b, a, x[:, j])
    r_plain = run_float64(plain, x).residuals
    r_lag = run_float64(lagged, xl).residuals
    for j, (_, _, res) in enumerate(plain.residuals):
        if res in ("r2_MA", "r1p_MA"):
            want = lfilter(b, a, r_plain[:, j])
            # equal up to float64 rounding of a residual that cancels large terms; without the
            # alignment the lag alone would leave a difference of the order of the residual
            err = np.abs(r_lag[:, j] - want).max()
            assert err < 1e-6 * np.abs(want).max()
            assert np.abs(lfilter(b, a, r_plain[:, j]) - run_float64(plain, xl).residuals[:, j]).max() > \
                1e3 * err
        else:
            assert np.array_equal(r_lag[:, j], r_plain[:, j])


def test_the_lag_section_has_unit_dc_gain(designs):
    _, lagged = designs
    for d in lagged.axes[0].chain.derived:
        if d.role == "sensor_alignment":
            b, a = np.asarray(d.section.b[0], float), np.asarray(d.section.a, float)
            assert abs(b.sum() / (1 - a.sum()) - 1) < 1e-12


@pytest.mark.parametrize("value, words", [
    ({"beta": {"lag_s": -0.01}}, ["sensor_dynamics.beta", "lag_s"]),
    ({"beta": {"lag_s": 0.0, "delay_s": 0.0}}, ["not both 0"]),
    ({"beta": {"lag_s": 0.01, "delay_s": 0.0001}}, ["delay_s", "one sample"]),
    ({"beta": {"tau": 0.01}}, ["sensor_dynamics.beta", "lag_s"]),
    ({"beta": 0.01}, ["sensor_dynamics.beta"]),
])
def test_bad_sensor_dynamics_name_the_key(value, words):
    with pytest.raises(ConfigError) as err:
        _config(value)
    assert all(w in str(err.value) for w in words), str(err.value)


def test_a_sensor_the_fdi_does_not_read_is_refused():
    cfg = _config({"gyro": {"lag_s": 0.01}})
    with pytest.raises(ConfigError, match="sensor_dynamics.*gyro"):
        design_firmware(cfg, fly_safe_banks(cfg))
