"""The Teensy 4.1 firmware's side of the bench (Section 6.1.2), outside the
compiled loop: set-point conversion and the 1 kHz measurement chain.

* set-points are sent as encoder ticks.  ``linear`` conversion (the paper):
  ``counts = round(beta_ref L_a / L_g * cpr)`` with the identified L_a, L_g,
  so symmetric tick commands give a slightly non-symmetric deflection;
  ``geometric``: the exact stroke of the commanded (pitch, yaw) pair.
* analog inputs (current demand, both currents, potentiometer): 50 Hz biquad;
* encoder: backward difference of the counts, then the 25 Hz biquad
  (the filtered derivative of Eq. 12);
* the IMU estimate arrives already filtered by its own EKF: not filtered.
"""
from __future__ import annotations

import math

import numpy as np

from sim_harness.sim import filters
from sim_harness.sim.config import Config
from sim_harness.sim.errors import ConfigError

CONVERSIONS = ("linear", "geometric")


def setpoint_counts(cfg: Config, plant, beta_ref: dict) -> np.ndarray:
    """Tick commands ``(n_ticks, n_axes)`` (integer-valued float) from deflection commands (rad)."""
    lim = math.radians(cfg.get("simulator.max_deflection_deg"))
    ref = np.stack([np.clip(beta_ref[a], -lim, lim) for a in cfg.axes], axis=1)
    mode = cfg.get("simulator.command_conversion", str)
    cpr = cfg.get("sensors.encoder_counts_per_rev", int) / (2 * math.pi)
    L_g = np.array([cfg.identified(a, "L_g") for a in cfg.axes])
    if mode == "linear":
        L_a = np.array([cfg.identified(a, "L_a") for a in cfg.axes])
        stroke = ref * L_a
    elif mode == "geometric":
        stroke = plant.strokes(ref)[0]
    else:
        raise ConfigError(cfg.path, "simulator.command_conversion", f"must be one of {list(CONVERSIONS)}")
    return np.rint(stroke / L_g * cpr)


def analog_filter(cfg: Config):
    """(b, a) of the 50 Hz analog-input biquad at the firmware rate."""
    return filters.lowpass_biquad(cfg.get("preprocessing.analog_lowpass_hz"),
                                  cfg.get("preprocessing.analog_lowpass_q"), cfg.get("firmware.sample_rate_hz"))


def derivative_filter(cfg: Config):
    """(b, a) of the 25 Hz encoder-derivative biquad at the firmware rate."""
    return filters.lowpass_biquad(cfg.get("preprocessing.encoder_derivative_lowpass_hz"),
                                  cfg.get("preprocessing.encoder_derivative_lowpass_q"),
                                  cfg.get("firmware.sample_rate_hz"))


def process(cfg: Config, tick_readings: dict) -> dict:
    """Filtered firmware signals at the ticks from raw tick readings.

    ``tick_readings`` holds ``i_ref_raw``, ``i_meas_1_raw``, ``i_meas_2_raw``,
    ``y_a_raw`` (A, m) and ``theta`` (rad, from counts).  Returns
    ``i_ref``, ``i_meas_1``, ``i_meas_2``, ``y_a``, ``theta_dot_raw``,
    ``theta_dot_f``.
    """
    b, a = analog_filter(cfg)
    out = {name: filters.apply(b, a, tick_readings[name + "_raw"]) for name in ("i_ref", "i_meas_1", "i_meas_2", "y_a")}
    out["theta_dot_raw"] = filters.backward_difference(tick_readings["theta"], cfg.sample_period)
    bd, ad = derivative_filter(cfg)
    out["theta_dot_f"] = filters.apply(bd, ad, out["theta_dot_raw"])
    return out
