"""Sensor models: what the Teensy's inputs read, before any fault or filter.

All functions are vectorised over samples; noise comes from the generator
passed in (seeded per sensor and axis by the caller).

* encoder: 2000 counts/rev quadrature, ``counts = floor(theta cpr + phase)``
* ADC: ``bits``-bit converter over ``+-full_scale``, round-to-nearest, clipped
* currents: the drive's analog outputs (demand, actual) read by the ADC;
  the second current sensor is made as the paper made it (6.2):
  ``y2 = gain * y1 + more noise``
* potentiometer: nozzle-side stroke with gain error, bias, cubic
  nonlinearity and noise, read by the ADC over the +-32 mm travel
* IMU/EKF: first-order lag, cross-axis misalignment, calibration offset,
  noise, sampled at ``rate_hz`` and delivered ``latency_s`` later (held).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter


def encoder_counts(theta: np.ndarray, counts_per_rad: float, phase: float) -> np.ndarray:
    """Integer encoder counts (int64) of the motor angle (rad)."""
    return np.floor(theta * counts_per_rad + phase).astype(np.int64)


def adc(x: np.ndarray, bits: int, full_scale: float) -> np.ndarray:
    """Quantise to ``2**bits`` levels over ``[-full_scale, full_scale]``."""
    lsb = 2 * full_scale / 2 ** bits
    return np.clip(np.rint(x / lsb), -(2 ** (bits - 1)), 2 ** (bits - 1) - 1) * lsb


def current_readings(i_true, i_demand, *, bias, noise, demand_noise, second_gain, second_noise,
                     bits, full_scale, rng_1, rng_2, rng_d) -> dict:
    """Clean readings (A): ``i_ref_raw``, ``i_meas_1_raw``, ``i_meas_2_raw``."""
    n = i_true.shape[0]
    y1 = adc(i_true + bias + noise * rng_1.standard_normal(n), bits, full_scale)
    y2 = second_gain * y1 + second_noise * rng_2.standard_normal(n)
    yd = adc(i_demand + demand_noise * rng_d.standard_normal(n), bits, full_scale)
    return {"i_ref_raw": yd, "i_meas_1_raw": y1, "i_meas_2_raw": y2}


def potentiometer(stroke, *, travel, bias, gain_error, nonlinearity, noise, bits, rng) -> np.ndarray:
    """Stroke reading (m): ``(1+g) s + n3 (s/travel)^3 + bias + noise``, ADC over +-travel."""
    s = np.asarray(stroke, float)
    u = s / travel
    y = (1 + gain_error) * s + nonlinearity * (u * u * u) + bias + noise * rng.standard_normal(s.shape[0])
    return adc(y, bits, travel)


def imu(beta: np.ndarray, dt: float, *, axis: int, lag_s, cross_axis, offset, noise, rate_hz, latency_s,
        rng) -> np.ndarray:
    """IMU/EKF deflection estimate (rad) on a uniform grid of step ``dt``.

    ``beta`` is (n, n_axes) true deflections; returns the estimate for
    column ``axis``: lagged, coupled, offset, noisy, sample-and-hold at
    ``rate_hz`` with transport delay ``latency_s``.
    """
    n = beta.shape[0]
    other = beta[:, 1 - axis] if beta.shape[1] > 1 else 0.0
    x = beta[:, axis] + cross_axis * other
    if lag_s > 0:
        a = math.exp(-dt / lag_s)
        x = lfilter([1 - a], [1, -a], x, zi=[a * x[0]])[0] if n else x
    period = max(1, int(round(1.0 / (rate_hz * dt))))
    delay = int(round(latency_s / dt))
    k = np.arange(n)
    sample_idx = ((k - delay) // period) * period          # last update sampled at or before k - delay
    valid = sample_idx >= 0
    sample_idx = np.clip(sample_idx, 0, max(n - 1, 0))
    n_updates = n // period + 1
    update_noise = noise * rng.standard_normal(n_updates)
    est = x[sample_idx] + offset + update_noise[sample_idx // period]
    return np.where(valid, est, offset)
