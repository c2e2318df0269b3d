"""Identification experiments of paper Section 6.1.2, for the simulator and
as bench recipes (CSV current-demand profiles).

Both run with the position and speed loops open (the simulator's current
mode, ``Profile.kind == "current"``): the Teensy sends a current demand
straight to the drive.

* :func:`current_loop_profile` - the current-loop test: a seeded random
  binary sequence of small demands ``+-amplitude_a`` (default 0.3 A, below
  the ~1 A static-friction breakaway, so the EMA does not move and the
  back-EMF stays zero: Eq. 1 reduces to Eq. 2), minimum hold ``hold_ms``.
* :func:`mechanical_profile` - the mechanical test: a larger demand for a
  set time, then release, in both directions and at several levels
  (pulses ``+-levels_a`` held ``on_s``, rest ``off_s``), plus a small random
  binary dither on top during the pulses to excite the link resonance.

``write_recipes(directory)`` writes both as CSV (``time_s, <axis>_a``),
usable by ``tvcfdi simulate --experiment FILE.csv`` and on the bench.
:func:`run` simulates one, optionally noise- and disturbance-free.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from .profiles import Profile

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


def current_loop_profile(duration_s=3.0, amplitude_a=0.3, hold_ms=4, start_s=0.02, seed=0,
                         Ts=1e-3, axis="pitch", axes=("pitch", "yaw")) -> Profile:
    """Current-loop test: random binary demand ``+-amplitude_a`` (A) below breakaway."""
    t = np.arange(int(round(duration_s / Ts))) * Ts
    rng = np.random.default_rng(seed)
    u = amplitude_a * _random_binary(t.size, max(1, int(round(hold_ms * 1e-3 / Ts))), rng)
    u[t < start_s] = 0.0
    values = {a: (u if a == axis else np.zeros_like(t)) for a in axes}
    return Profile("ident_current_loop", "current", t, values,
                   {"amplitude_a": amplitude_a, "hold_ms": hold_ms, "seed": seed, "axes": [axis]})


def mechanical_profile(duration_s=12.0, levels_a=(1.8, 2.4, 3.0), on_s=0.6, off_s=0.9,
                       dither_a=0.4, dither_ms=8, start_s=0.2, seed=0, Ts=1e-3, axis="pitch",
                       axes=("pitch", "yaw")) -> Profile:
    """Mechanical test: demand pulses ``+-level`` (A) held ``on_s``, then ``off_s``
    at zero, cycling through ``levels_a`` and both signs, plus a random binary
    dither ``+-dither_a`` during the pulses. The largest level keeps the nozzle
    inside the +-9.5 deg limit switches on the Fly Safe bench (gravity
    restoring ~34 N m/rad)."""
    t = np.arange(int(round(duration_s / Ts))) * Ts
    rng = np.random.default_rng(seed)
    u = np.zeros_like(t)
    period = on_s + off_s
    k_pulse = np.floor((t - start_s) / period).astype(int)
    phase = (t - start_s) - k_pulse * period
    on = (t >= start_s) & (phase < on_s)
    n_levels = len(levels_a)
    lev = np.asarray(levels_a)[(k_pulse // 2) % n_levels]
    sign = np.where(k_pulse % 2 == 0, 1.0, -1.0)
    dither = dither_a * _random_binary(t.size, max(1, int(round(dither_ms * 1e-3 / Ts))), rng)
    u[on] = (sign * lev + dither)[on]
    values = {a: (u if a == axis else np.zeros_like(t)) for a in axes}
    return Profile("ident_mechanical", "current", t, values,
                   {"levels_a": list(levels_a), "on_s": on_s, "off_s": off_s, "dither_a": dither_a,
                    "seed": seed, "axes": [axis]})


PROFILES = {"current_loop": current_loop_profile, "mechanical": mechanical_profile}


def run(test, config=None, noise=True, seed=0, overrides=None, **profile_kwargs):
    """Simulate identification test ``test`` ("current_loop" | "mechanical").

    ``noise=False`` merges :data:`NOISE_FREE` into ``overrides``."""
    from .simulator import simulate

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


if __name__ == "__main__":  # python3 -m sim_harness.identification DIR
    import sys

    for p in write_recipes(sys.argv[1] if len(sys.argv) > 1 else "."):
        print(p)


# --- the "true" parameters of the synthesis models, from the bench tables ----

def linearised_current_loop(config=None, axis="pitch"):
    """(A, B, C) of the true bench at rest in current mode, demand -> winding
    current: drive PI, sense filter, winding, back-EMF and the friction's
    presliding spring (linear below breakaway). Central differences."""
    from .config import load_config
    from .plant import build_plant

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
    (driving efficiency ``eta``), and ``k_e = m g l_cg`` (the gravity
    stiffness linearised at zero deflection)."""
    from .config import load_config

    cfg = load_config(config)
    out = {n: cfg.bench(axis, n) for n in ("k_t", "J_a", "b_a", "L_g", "eta", "k_s", "d_s", "L_a",
                                           "J_e", "b_e")}
    out["k_e"] = (cfg.get("simulator.gimbal.engine_mass_kg") * cfg.get("simulator.gimbal.gravity_m_s2")
                  * cfg.get("simulator.gimbal.cog_distance_m"))
    return out
