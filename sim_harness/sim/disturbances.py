"""Seeded load disturbances on the log-row grid.

* operator pushes on the nozzle: Poisson arrivals (rate ``pulse_rate_hz``),
  half-sine torque pulses, peak uniform in ``+-pulse_torque_nm``, duration
  uniform in ``pulse_duration_s``;
* vehicle-induced low-frequency nozzle load: white noise through a
  2nd-order Butterworth low-pass at ``load_bandwidth_hz``, scaled to
  ``load_torque_rms_nm``;
* motor-side torque ``d`` of Eq. (4): same construction with
  ``motor_torque_rms_nm`` / ``motor_bandwidth_hz``.

A scenario may override any of these keys (its ``[disturbances]`` table);
``enabled = false`` turns all of them off.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.signal import butter, lfilter

from sim_harness.sim.config import Config
from sim_harness.sim.errors import ConfigError

KEYS = ("pulse_rate_hz", "pulse_torque_nm", "pulse_duration_s", "load_torque_rms_nm",
        "load_bandwidth_hz", "motor_torque_rms_nm", "motor_bandwidth_hz")


def settings(cfg: Config, overrides: dict | None = None) -> dict:
    """Disturbance settings from ``[simulator.disturbances]`` plus overrides."""
    base = cfg.get("simulator.disturbances", dict)
    merged = dict(base, **(overrides or {}))
    if merged.get("enabled", True) is False:
        return {k: 0.0 for k in KEYS} | {"pulse_duration_s": [0.1, 0.1]}
    out = {}
    for k in KEYS:
        if k not in merged:
            raise ConfigError(cfg.path, f"simulator.disturbances.{k}", "missing")
        v = merged[k]
        if k == "pulse_duration_s":
            if not (isinstance(v, list) and len(v) == 2 and 0 < v[0] <= v[1]):
                raise ConfigError(cfg.path, f"simulator.disturbances.{k}", "expected [min, max] with 0 < min <= max")
        elif isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0:
            raise ConfigError(cfg.path, f"simulator.disturbances.{k}", f"expected a number >= 0, got {v!r}")
        out[k] = v
    return out


def coloured_noise(rng: np.random.Generator, n: int, dt: float, rms: float, bandwidth_hz: float) -> np.ndarray:
    """Gaussian noise low-passed (2nd-order Butterworth) with the given steady RMS."""
    if rms <= 0 or bandwidth_hz <= 0 or n == 0:
        return np.zeros(n)
    b, a = butter(2, min(bandwidth_hz * 2 * dt, 0.99))
    impulse = lfilter(b, a, np.r_[1.0, np.zeros(int(20 / (bandwidth_hz * dt)))])
    gain = math.sqrt(float(np.sum(impulse ** 2)))
    warm = min(n, int(5 / (bandwidth_hz * dt)))
    w = rng.standard_normal(n + warm)
    return lfilter(b, a, w)[warm:] * (rms / gain)


def torque_pulses(rng: np.random.Generator, t: np.ndarray, rate_hz: float, peak: float,
                  duration: tuple[float, float]) -> np.ndarray:
    """Sum of half-sine pulses at Poisson arrival times."""
    out = np.zeros_like(t)
    if rate_hz <= 0 or peak <= 0 or t.size == 0:
        return out
    T = float(t[-1])
    n = rng.poisson(rate_hz * T)
    starts = rng.uniform(0, T, n)
    amps = rng.uniform(-peak, peak, n)
    durs = rng.uniform(duration[0], duration[1], n)
    dt = float(t[1] - t[0])
    for s, a, d in zip(starts, amps, durs):
        i0, i1 = int(s / dt), min(t.size, int((s + d) / dt) + 1)
        out[i0:i1] += a * np.sin(math.pi * np.clip((t[i0:i1] - s) / d, 0, 1))
    return out


def torques(cfg: Config, t_rows: np.ndarray, rng_for, overrides: dict | None = None) -> np.ndarray:
    """Disturbance torques ``(n_rows, n_axes, 2)``: ``[..., 0]`` motor side,
    ``[..., 1]`` nozzle side (N m).  ``rng_for(name)`` gives a seeded generator."""
    s = settings(cfg, overrides)
    n = t_rows.size
    dt = float(t_rows[1] - t_rows[0]) if n > 1 else cfg.log_period
    out = np.zeros((n, len(cfg.axes), 2))
    for k, axis in enumerate(cfg.axes):
        out[:, k, 0] = coloured_noise(rng_for(f"disturbance.motor.{axis}"), n, dt,
                                      s["motor_torque_rms_nm"], s["motor_bandwidth_hz"])
        out[:, k, 1] = (coloured_noise(rng_for(f"disturbance.load.{axis}"), n, dt,
                                       s["load_torque_rms_nm"], s["load_bandwidth_hz"])
                        + torque_pulses(rng_for(f"disturbance.pulses.{axis}"), t_rows, s["pulse_rate_hz"],
                                        s["pulse_torque_nm"], tuple(s["pulse_duration_s"])))
    return out
