"""Identification experiments of paper Section 6.1.2, for the simulator and
as bench recipes (CSV current-demand profiles).

Both run with the position and speed loops open (the simulator's current
mode, ``Profile.kind == "current"``): the Teensy sends a current demand
straight to the drive.

* :func:`current_loop_profile` - the current-loop test: a seeded random
  sign-alternating multi-level sequence of demands up to ``amplitude_a``
  (default 0.8 A, below the ~1 A static-friction breakaway, so the EMA does
  not move and the back-EMF stays zero: Eq. 1 reduces to Eq. 2), minimum
  hold ``hold_ms``.
* :func:`mechanical_profile` - the mechanical test: a larger demand (3 A,
  above breakaway) for a set time (48 s: the gimbal damping ``b_e`` needs it,
  docs/identification.md), as a zero-mean 5-40 Hz chirp, so that the nozzle
  moves by ~+-0.5 deg about zero and the link resonance is excited.

``write_recipes(directory)`` writes both as CSV (``time_s, <axis>_a``),
usable by ``tvcfdi simulate --experiment FILE.csv`` and on the bench.
:func:`run` simulates one, optionally noise- and disturbance-free.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from codegen.apps.fly_safe import fly_safe_design
from codegen.config import DEFAULT_CONFIG
from codegen.config import load_config as load_fdi_config
from codegen.identify.estimators import nozzle_combinations
from codegen.identify.report import identified_table, replace_table
from sim_harness.sim.config import load_config
from sim_harness.sim.plant import build_plant
from sim_harness.sim.profiles import Profile
from sim_harness.sim.simulator import simulate
from sim_harness.verify.reference import firmware_inputs, run_float64

#: overrides that switch the simulator's random noise and disturbances off
#: (quantisation, sensor biases, friction and the IMU lag stay: they are physics)
NOISE_FREE = {
    "simulator.disturbances.enabled": False,
    "sensors.current.noise_a": 0.0, "sensors.current.demand_noise_a": 0.0,
    "sensors.current.second_sensor_noise_a": 0.0,
    "sensors.potentiometer.noise_m": 0.0, "sensors.imu.noise_deg": 0.0,
}


def _random_binary(n, hold, rng):
    """+-1 sequence of n samples, each level held a random 1..4 x ``hold`` samples."""
    out = np.empty(n)
    k, level = 0, 1.0
    while k < n:
        m = hold * int(rng.integers(1, 5))
        out[k:k + m] = level
        level = -level
        k += m
    return out


def _random_multilevel(n, hold, rng, low=0.2):
    """Alternating-sign sequence of n samples, each level held a random
    1..4 x ``hold`` samples, magnitude uniform in ``[low, 1]``: the levels
    (and so the settled currents) fall at random places between two ADC
    codes, so the output quantisation error does not repeat with the
    input (a two-level sequence settles on the same two codes every time,
    and their rounding errors bias the fit)."""
    out = np.empty(n)
    k, sign = 0, 1.0
    while k < n:
        m = hold * int(rng.integers(1, 5))
        out[k:k + m] = sign * rng.uniform(low, 1.0)
        sign = -sign
        k += m
    return out


def current_loop_profile(duration_s=12.0, amplitude_a=0.8, hold_ms=2, start_s=0.02, seed=0,
                         Ts=1e-3, axis="pitch", axes=("pitch", "yaw"), levels="multi") -> Profile:
    """Current-loop test: random sign-alternating demand, peak ``amplitude_a``
    (A, below the ~1 A breakaway), levels held 1-4 x ``hold_ms``; ``levels``
    "multi" (default: magnitudes uniform in 20-100 % of the peak, see
    :func:`_random_multilevel`) or "binary" (+-amplitude_a)."""
    t = np.arange(int(round(duration_s / Ts))) * Ts
    rng = np.random.default_rng(seed)
    gen = _random_multilevel if levels == "multi" else _random_binary
    u = amplitude_a * gen(t.size, max(1, int(round(hold_ms * 1e-3 / Ts))), rng)
    u[t < start_s] = 0.0
    values = {a: (u if a == axis else np.zeros_like(t)) for a in axes}
    return Profile("ident_current_loop", "current", t, values,
                   {"amplitude_a": amplitude_a, "hold_ms": hold_ms, "seed": seed, "levels": levels,
                    "axes": [axis]})


def mechanical_profile(duration_s=48.0, amplitude_a=3.0, f0_hz=5.0, f1_hz=40.0, rise=0.7, start_s=0.2, seed=0,
                       Ts=1e-3, axis="pitch", axes=("pitch", "yaw")) -> Profile:
    """Mechanical test: a zero-mean exponential chirp of the current demand,
    ``amplitude_a`` (A, 3x the breakaway: the EMA slides) from ``f0_hz`` to
    ``f1_hz`` over the test. It moves the nozzle by about +-0.5 deg around
    zero (inside the linearisation of the gimbal geometry and gravity) and
    excites the link resonance (~26 Hz on the Fly Safe bench) through the
    motor angle, which is the estimator's input. ``seed`` is unused (the
    chirp is deterministic); kept for a uniform interface."""
    t = np.arange(int(round(duration_s / Ts))) * Ts
    T = max(duration_s - start_s, Ts)
    tau = np.clip(t - start_s, 0.0, None)
    k = math.log(f1_hz / f0_hz)
    phase = 2 * math.pi * f0_hz * T / k * (np.exp(tau / T * k) - 1.0)
    f = f0_hz * np.exp(tau / T * k)
    u = np.where(t >= start_s, amplitude_a * (f / f0_hz) ** rise * np.sin(phase), 0.0)
    values = {a: (u if a == axis else np.zeros_like(t)) for a in axes}
    return Profile("ident_mechanical", "current", t, values,
                   {"amplitude_a": amplitude_a, "f0_hz": f0_hz, "f1_hz": f1_hz, "rise": rise,
                    "axes": [axis]})


PROFILES = {"current_loop": current_loop_profile, "mechanical": mechanical_profile}


def simulate_experiment(test, config=None, noise=True, seed=0, overrides=None, **profile_kwargs):
    """Simulate identification test ``test`` ("current_loop" | "mechanical").

    ``noise=False`` merges :data:`NOISE_FREE` into ``overrides``."""
    prof = PROFILES[test](seed=seed, **profile_kwargs)
    over = dict(NOISE_FREE) if not noise else {}
    over.update(overrides or {})
    return simulate(config=config, experiment=prof, seed=seed, overrides=over or None)


def write_recipe(profile: Profile, path) -> Path:
    """Write a current profile as the CSV the simulator and the bench read."""
    path = Path(path)
    axes = profile.params.get("axes") or list(profile.values)
    with open(path, "w", newline="") as fh:
        fh.write(f"# tvcfdi identification recipe {profile.name}: current demand (A), loops open\n")
        w = csv.writer(fh)
        w.writerow(["time_s"] + [f"{a}_a" for a in axes])
        for k, tk in enumerate(profile.time):
            w.writerow([f"{tk:.4f}"] + [f"{profile.values[a][k]:.4f}" for a in axes])
    return path


def write_recipes(directory, seed=0):
    """Both recipes as CSV files in ``directory``; returns their paths."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    return [write_recipe(fn(seed=seed), d / f"ident_{name}.csv") for name, fn in PROFILES.items()]


if __name__ == "__main__":  # python3 -m tvcfdi.identification.experiments DIR
    import sys

    for p in write_recipes(sys.argv[1] if len(sys.argv) > 1 else "."):
        print(p)


# --- the "true" parameters of the synthesis models, from the bench tables ----

def linearised_current_loop(config=None, axis="pitch"):
    """(A, B, C) of the true bench at rest in current mode, demand -> winding
    current: drive PI, sense filter, winding, back-EMF and the friction's
    presliding spring (linear below breakaway). Central differences."""
    cfg = load_config(config)
    plant = build_plant(cfg, {a: "current" for a in cfg.axes})
    n = plant.n_states
    k = cfg.axes.index(axis)
    x0 = np.zeros(len(cfg.axes) * n)
    u0 = plant.inputs()
    A, B = plant.linearise(x0, u0, [k * plant.kernel.input_width + 1])
    idx = slice(k * n, (k + 1) * n)
    A, B = A[idx, idx], B[idx]
    C = np.zeros((1, n))
    C[0, plant.kernel.cont_states.index("i")] = 1.0
    return A, B, C


def current_loop_truth(config=None, axis="pitch", profile=None, K_p=2.5, dt=5e-4):
    """Eq. (2) parameters ``{L_m, R_m, K_p, K_i}`` that best reproduce the true
    bench's linearised current loop (:func:`linearised_current_loop`) on the
    demand of ``profile`` (default :func:`current_loop_profile`), sampled every
    ``dt``: the output-error projection of the true (4th-or-higher order)
    loop onto the model class, with ``K_p`` fixed (Eq. 2 has one free scale)."""
    from scipy import signal
    from scipy.optimize import least_squares

    A, B, C = linearised_current_loop(config, axis)
    prof = profile or current_loop_profile()
    u = np.repeat(prof.values[axis], int(round((prof.time[1] - prof.time[0]) / dt)))
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, C, np.zeros((1, 1))), dt, method="zoh")
    _, y, _ = signal.dlsim((Ad, Bd, Cd, Dd, dt), u)
    y = y.ravel()

    def resid(p):
        L, R, Ki = np.exp(p)
        nd, dd, _ = signal.cont2discrete(([K_p, Ki], [L, R + K_p, Ki]), dt, method="zoh")
        return signal.lfilter(nd.ravel(), dd, u) - y

    sol = least_squares(resid, np.log([1e-3, 0.5, 2000.0]), x_scale=1.0, xtol=1e-14, ftol=1e-14)
    L, R, Ki = np.exp(sol.x)
    return {"L_m": float(L), "R_m": float(R), "K_p": float(K_p), "K_i": float(Ki)}


def mechanical_truth(config=None, axis="pitch"):
    """Eq. (4) parameters of the true bench: the ``[axes.<axis>.bench]`` values
    (driving efficiency ``eta``), ``k_e = m g l_cg`` (gravity torque
    ``-m g l_cg sin beta`` linearised at beta = 0) and ``L_a`` (the exact
    gimbal geometry's ``ds/dbeta`` at beta = 0 equals ``L_a``: actuator
    parallel to the gimbal axis at rest, sim_harness.sim.plant)."""
    cfg = load_config(config)
    out = {n: cfg.bench(axis, n) for n in ("k_t", "J_a", "b_a", "L_g", "eta", "k_s", "d_s", "L_a",
                                           "J_e", "b_e")}
    out["k_e"] = (cfg.get("simulator.gimbal.engine_mass_kg") * cfg.get("simulator.gimbal.gravity_m_s2")
                  * cfg.get("simulator.gimbal.cog_distance_m"))
    return out


def nozzle_truth(config=None, axis="pitch"):
    """True values of what the mechanical test identifies: the nozzle
    combinations ``a0, a1, c0, c1`` of :func:`codegen.identify.estimators.nozzle_combinations`
    at :func:`mechanical_truth`, and the sensor nuisances: potentiometer scale
    ``k_pot = (1 + potentiometer_gain_error) L_a``, IMU lag ``tau_imu`` and
    delay ``D_imu`` (``[sensors.imu]``)."""
    cfg = load_config(config)
    p = mechanical_truth(config, axis)
    out = nozzle_combinations(p)
    out["k_pot"] = (1 + cfg.bench(axis, "potentiometer_gain_error")) * p["L_a"]
    out["tau_imu"] = cfg.get("sensors.imu.lag_s")
    out["D_imu"] = cfg.get("sensors.imu.latency_s")
    return out


# --- fault-free residual RMS: identified vs true parameters ------------------------

def truth_values(config=None, axis="pitch", current_loop=None):
    """A full ``[axes.<axis>.identified]`` set at the truth mapping: the
    mechanical :func:`mechanical_truth` values and the current loop's
    projection ``current_loop`` (default :func:`current_loop_truth`)."""
    out = dict(mechanical_truth(config, axis))
    out.update(current_loop or current_loop_truth(config, axis))
    return out


def write_truth_config(path, values, config_path=None, axis="pitch"):
    """Configuration file equal to ``config_path`` (default the built-in one)
    but with ``[axes.<axis>.identified]`` = ``values``."""
    src = Path(config_path or DEFAULT_CONFIG)
    text = replace_table(src.read_text(), f"axes.{axis}.identified", identified_table(axis, values, []))
    Path(path).write_text(text)
    return Path(path)


def residual_rms(config_path, logs, axis="pitch"):
    """Fault-free RMS of every residual of ``axis`` with the firmware design of
    ``config_path``, float64 reference (:func:`sim_harness.verify.reference.run_float64`)
    on each log of ``logs`` (``{name: SimLog}``), the inhibit and start-up trim
    windows excluded: ``{log name: {residual: rms}}``."""
    design = fly_safe_design(load_fdi_config(config_path))
    skip = design.settings.settle_samples
    out = {}
    for name, log in logs.items():
        res = run_float64(design, firmware_inputs(design, log)).residuals[skip:]
        out[name] = {r: float(np.sqrt(np.mean(res[:, j] ** 2)))
                     for j, (ax, _, r) in enumerate(design.residuals) if ax == axis}
    return out
