"""Reference profiles: the paper's three experiments, identification
current profiles, and user CSV files.

A profile is sampled on the firmware tick grid ``t_k = k Ts``.  Position
profiles give the nozzle deflection command ``beta_ref`` (rad) per axis;
current profiles give the drive current demand (A) with the position and
speed loops open, as in the paper's current-loop identification (6.1.2).
Axes not listed in ``axes`` stay at zero.
"""
from __future__ import annotations

import csv
import inspect
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from sim_harness.sim.errors import ProfileError, checked_number

DEG = math.pi / 180.0
#: longest run in firmware ticks: a run is held in memory (~1 kB per tick
#: over every column), so 2e7 ticks (5.6 h at 1 kHz) is ~20 GB
MAX_TICKS = 20_000_000


def tick_grid(duration, Ts, where="<experiment>"):
    """``t_k = k Ts`` for the ``round(duration / Ts)`` ticks of a run (s);
    refuses a duration that is not finite and positive, shorter than one
    tick, or longer than :data:`MAX_TICKS` ticks, naming ``where``."""
    T = checked_number(duration, lambda why: ProfileError(where, "duration", why), positive=True)
    ticks = T / Ts                  # may be inf for T near the float maximum: compared before rounding
    if not ticks < MAX_TICKS + 0.5:
        raise ProfileError(where, "duration", f"{T!r} s is {ticks:.3g} samples of {Ts:g} s; at most "
                                              f"{MAX_TICKS} are simulated in one run")
    n = round(ticks)
    if n < 1:
        raise ProfileError(where, "duration", f"{T!r} s is shorter than one sample ({Ts:g} s)")
    return np.arange(n) * Ts


@dataclass(frozen=True)
class Profile:
    """``values[axis]`` sampled at ``time`` (s); ``kind`` is "position"
    (beta_ref, rad) or "current" (current demand, A)."""

    name: str
    kind: str
    time: np.ndarray
    values: dict
    params: dict = field(default_factory=dict)


def rate_limit(x: np.ndarray, max_rate: float, Ts: float) -> np.ndarray:
    """First-order rate limiter: |x[k] - x[k-1]| <= max_rate Ts."""
    step = max_rate * Ts
    if x.size < 2 or np.max(np.abs(np.diff(x))) <= step:
        return x.copy()
    out = np.empty_like(x)
    prev = float(x[0]) if x.size else 0.0
    for k, v in enumerate(x.tolist()):
        prev += min(max(v - prev, -step), step)
        out[k] = prev
    return out


def smoothstep(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """Raised-cosine transition 0 -> 1 between t0 and t1."""
    u = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(math.pi * u)


# --- position experiments ----------------------------------------------------

def steps(t: np.ndarray, amplitudes_deg=(1, 2, 3, 4, 5, 6, 7, 8), hold_s: float = 1.5,
          rest_s: float = 1.0) -> np.ndarray:
    """Experiment 1: steps of increasing amplitude, 0 -> +a -> 0 -> -a -> 0 per amplitude."""
    levels = [0.0]
    for a in amplitudes_deg:
        levels += [a, 0.0, -a, 0.0]
    idx = np.clip(((t - rest_s) // hold_s).astype(int) + 1, 0, len(levels) - 1)
    idx[t < rest_s] = 0
    return np.asarray(levels)[idx] * DEG


def steps_duration(amplitudes_deg=(1, 2, 3, 4, 5, 6, 7, 8), hold_s: float = 1.5, rest_s: float = 1.0) -> float:
    return rest_s + 4 * len(amplitudes_deg) * hold_s + hold_s


def sine_sweep(t: np.ndarray, f0_hz: float = 0.05, f1_hz: float = 1.5, amplitude_deg: float = 5.0,
               max_rate_deg_s: float = 15.0, fade_s: float = 1.0, sweep_s: float | None = None) -> np.ndarray:
    """Experiment 2: linear chirp f0 -> f1 over ``sweep_s`` (default: the run),
    amplitude ``min(A, max_rate / (2 pi f))`` so the rate stays within the
    nozzle's 15 deg/s, faded in over ``fade_s``."""
    T = sweep_s or (float(t[-1]) if t.size else 1.0)
    f = f0_hz + (f1_hz - f0_hz) * np.clip(t / T, 0.0, 1.0)
    phase = 2 * math.pi * np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(t))])
    amp = np.minimum(amplitude_deg, max_rate_deg_s / (2 * math.pi * f))
    return amp * smoothstep(t, 0.0, fade_s) * np.sin(phase) * DEG


def mission(t: np.ndarray, seed: int = 7, boostback_deg: float = 6.5, landing_deg: float = 6.0,
            ascent_deg: float = 1.2, max_rate_deg_s: float = 15.0) -> np.ndarray:
    """Experiment 3: a reusable-rocket mission (normalised deflections).

    Ascent (0-100 s, small trajectory-following deflections and a pitch
    kick), boostback (100-130 s, high deflection), coast and aerodynamic
    re-entry (130-160 s, small), landing (160 s on, high and dynamic).
    ``seed`` varies the small random components.
    """
    rng = np.random.default_rng(seed)
    ph = rng.uniform(0, 2 * math.pi, 6)
    a = ascent_deg * (0.5 * np.sin(2 * math.pi * 0.05 * t + ph[0]) + 0.3 * np.sin(2 * math.pi * 0.21 * t + ph[1])
                      + 0.2 * np.sin(2 * math.pi * 0.53 * t + ph[2]))
    ascent = a * (1 - smoothstep(t, 95, 100)) + 1.5 * ascent_deg * (smoothstep(t, 8, 12) - smoothstep(t, 25, 35))
    boost = boostback_deg * (smoothstep(t, 100, 104) - smoothstep(t, 126, 130)) * (
        1 + 0.12 * np.sin(2 * math.pi * 0.35 * t + ph[3]))
    reentry = 0.5 * ascent_deg * np.sin(2 * math.pi * 0.12 * t + ph[4]) * (
        smoothstep(t, 130, 134) - smoothstep(t, 156, 160))
    landing = smoothstep(t, 160, 163) * (landing_deg * 0.7 * np.sin(2 * math.pi * 0.18 * (t - 160))
                                         + landing_deg * 0.3 * np.sin(2 * math.pi * 0.6 * (t - 160) + ph[5]))
    ref = (ascent + boost + reentry + landing) * DEG
    dt = float(t[1] - t[0]) if t.size > 1 else 1e-3
    return rate_limit(ref, max_rate_deg_s * DEG, dt)


# --- current (identification) experiments -------------------------------------

def current_step(t: np.ndarray, amplitude_a: float = 0.5, start_s: float = 0.05) -> np.ndarray:
    """Current-loop identification: a small current step below the ~1 A breakaway."""
    return np.where(t >= start_s, amplitude_a, 0.0)


def current_ramp(t: np.ndarray, rate_a_s: float = 0.5, start_s: float = 0.1, peak_a: float = 2.0) -> np.ndarray:
    """Slow current ramp 0 -> peak: shows the static-friction breakaway."""
    return np.clip((t - start_s) * rate_a_s, 0.0, peak_a)


@dataclass(frozen=True)
class Experiment:
    kind: str
    generator: Callable
    default_duration: Callable[..., float]


EXPERIMENTS: dict[str, Experiment] = {
    "step": Experiment("position", steps, steps_duration),
    "sine": Experiment("position", sine_sweep, lambda **_: 40.0),
    "mission": Experiment("position", mission, lambda **_: 200.0),
    "current_step": Experiment("current", current_step, lambda **_: 0.3),
    "current_ramp": Experiment("current", current_ramp, lambda **_: 4.0),
}


def make_profile(experiment: str, Ts: float = 1e-3, duration: float | None = None,
                 axes=("pitch",), all_axes=("pitch", "yaw"), **params) -> Profile:
    """Sample a named experiment (or a CSV file path) on the tick grid."""
    if experiment not in EXPERIMENTS:
        path = Path(experiment)
        if path.suffix.lower() == ".csv" or path.exists():
            return load_csv_profile(path, Ts=Ts, duration=duration, all_axes=all_axes)
        raise ProfileError("<experiment>", "experiment",
                           f"unknown experiment {experiment!r}; choose one of {sorted(EXPERIMENTS)} or a CSV file")
    exp = EXPERIMENTS[experiment]
    for name, value in params.items():     # numbers of the generator (amplitude_deg=inf would run)
        for x in (value if isinstance(value, (tuple, list)) else (value,)):
            if isinstance(x, (int, float)) and not isinstance(x, bool):
                checked_number(x, lambda why, name=name: ProfileError("<experiment>", name, why))
    for a in axes:
        if a not in all_axes:
            raise ProfileError("<experiment>", "axes", f"unknown axis {a!r}")
    # seeded generators give each moving axis its own variant (seed + axis index)
    seeded = "seed" in inspect.signature(exp.generator).parameters
    try:
        T = duration if duration is not None else exp.default_duration(**params)
        t = tick_grid(T, Ts)
        values = {}
        for k, a in enumerate(all_axes):
            if a not in axes:
                values[a] = np.zeros_like(t)
            elif seeded:
                kw = dict(params)
                kw["seed"] = kw.get("seed", inspect.signature(exp.generator).parameters["seed"].default) + k
                values[a] = exp.generator(t, **kw)
            else:
                values[a] = exp.generator(t, **params)
    except TypeError as exc:
        raise ProfileError("<experiment>", experiment, f"bad parameters: {exc}") from None
    return Profile(experiment, exp.kind, t, values, dict(params, axes=list(axes)))


def load_csv_profile(path, Ts: float = 1e-3, duration: float | None = None,
                     all_axes=("pitch", "yaw")) -> Profile:
    """A user profile: CSV with a ``time_s`` column and per-axis columns
    ``<axis>_deg`` or ``<axis>_rad`` (position) or ``<axis>_a`` (current).

    Linear interpolation onto the tick grid; the last value is held.
    Errors name the file, the line and the column.
    """
    path = Path(path)
    try:
        fh = open(path, newline="")
    except OSError as exc:
        raise ProfileError(path, "<file>", exc.strerror or str(exc)) from None
    with fh:
        reader = csv.reader(row for row in fh if not row.lstrip().startswith("#"))
        header = next(reader, None)
        if not header:
            raise ProfileError(path, "<header>", "empty file")
        header = [h.strip() for h in header]
        if "time_s" not in header:
            raise ProfileError(path, "time_s", f"missing time column (header is {header})")
        cols = {}
        kind = None
        for h in header:
            if h == "time_s":
                continue
            axis, _, unit = h.rpartition("_")
            if axis not in all_axes or unit not in ("deg", "rad", "a"):
                raise ProfileError(path, h, f"unknown column; expected <axis>_deg|_rad|_a with axis in {list(all_axes)}")
            k = "current" if unit == "a" else "position"
            if kind not in (None, k):
                raise ProfileError(path, h, "cannot mix current (_a) and position columns")
            kind = k
            cols[h] = (axis, unit)
        rows = []
        for line_no, row in enumerate(reader, start=2):
            if not any(c.strip() for c in row):
                continue
            if len(row) != len(header):
                raise ProfileError(path, f"line {line_no}", f"expected {len(header)} fields, got {len(row)}")
            vals = []
            for h, c in zip(header, row):
                try:
                    v = float(c)
                except ValueError:
                    raise ProfileError(path, f"line {line_no}, column {h}", f"not a number: {c!r}") from None
                if not math.isfinite(v):
                    raise ProfileError(path, f"line {line_no}, column {h}", f"not finite: {c!r}")
                vals.append(v)
            rows.append(vals)
    if kind is None:
        raise ProfileError(path, "<header>", "no axis column")
    if len(rows) < 2:
        raise ProfileError(path, "<data>", "need at least two rows")
    data = np.asarray(rows)
    tcol = data[:, header.index("time_s")]
    bad = np.nonzero(np.diff(tcol) <= 0)[0]
    if bad.size:
        raise ProfileError(path, f"line {bad[0] + 3}, column time_s", "time must increase strictly")
    t = tick_grid(duration if duration is not None else float(tcol[-1]), Ts, path)
    values = {a: np.zeros_like(t) for a in all_axes}
    for h, (axis, unit) in cols.items():
        v = np.interp(t, tcol, data[:, header.index(h)])
        values[axis] = v * DEG if unit == "deg" else v
    return Profile(path.name, kind, t, values, {"file": str(path)})
