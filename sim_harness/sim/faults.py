"""Fault scenarios (TOML) and their injection.

Every fault is reduced to three per-sample channel arrays on the log-row
grid, applied to a clean reading ``x`` as

    faulty = held value            where hold      (stuck-at last value)
           = (1 + scale) x + offset  elsewhere

which covers the six fault types:

===============  ==============================================  ==================
type             fields (besides axis, signal, start_s, stop_s)  effect
===============  ==============================================  ==================
bias             magnitude                                       offset = magnitude
drift            rate (unit/s)                                   offset = rate (t - start)
stuck            value (optional)                                hold last / offset=value, scale=-1
noise            sigma                                           offset = sigma N(0,1), seeded
intermittent     magnitude, period_s, duty                       offset = magnitude while on
scale            factor                                          scale = factor - 1
===============  ==============================================  ==================

A fault is active on samples with ``start_s <= t < stop_s`` (integer sample
indices ``ceil(start/dt)`` .. ``ceil(stop/dt) - 1``).

Modes (``[scenario] mode``): ``virtual`` as the paper (Remark 8): the
reading is altered after the control loops have read it, so nothing reacts;
``power_unit`` (f1_PS) is then added to the current-demand reading the FDI
sees (Eq. 3 adds f1_PS to i_ref).  ``physical``: the encoder fault enters
the Teensy position loop, the ``i_meas_1`` fault the drive's current loop
(sensor 1 is the drive's own sensor) and ``power_unit`` offsets the current
the drive regulates; the other sensors feed no loop, so both modes agree
for them.
"""
from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sim_harness.sim.disturbances import KEYS as DISTURBANCE_KEYS
from sim_harness.sim.errors import ScenarioError, read_toml

DEG = math.pi / 180.0
# signal -> (unit family, description)
SIGNALS = {
    "power_unit": ("current", "f1_PS: additive fault of the whole power unit"),
    "i_ref": ("current", "current-demand reading"),
    "i_meas_1": ("current", "first current sensor (f2_PS)"),
    "i_meas_2": ("current", "second current sensor"),
    "theta": ("angle", "encoder motor angle (applied in counts)"),
    "theta_dot_f": ("rate", "filtered encoder derivative (f1_MA)"),
    "beta": ("angle", "IMU nozzle angle (f2_MA)"),
    "y_a": ("length", "potentiometer stroke (f3_MA)"),
}
UNITS = {
    "current": {"A": 1.0, "mA": 1e-3},
    "angle": {"rad": 1.0, "deg": DEG, "rev": 2 * math.pi, "mrad": 1e-3},
    "rate": {"rad/s": 1.0, "deg/s": DEG, "rpm": 2 * math.pi / 60},
    "length": {"m": 1.0, "mm": 1e-3, "um": 1e-6},
}
TYPES = {
    "bias": ("magnitude",),
    "drift": ("rate",),
    "stuck": (),
    "noise": ("sigma",),
    "intermittent": ("magnitude", "period_s", "duty"),
    "scale": ("factor",),
}
OPTIONAL = {"stuck": ("value",)}
COMMON = ("axis", "signal", "type", "start_s", "stop_s", "unit", "label")
MODES = ("virtual", "physical")
PHYSICAL_CHANNELS = {"theta": "counts", "i_meas_1": "isense", "power_unit": "power"}


@dataclass(frozen=True)
class Fault:
    """One scheduled fault; numeric fields already in SI units."""

    axis: str
    signal: str
    type: str
    start_s: float
    stop_s: float = math.inf
    magnitude: float = 0.0
    rate: float = 0.0
    sigma: float = 0.0
    period_s: float = 1.0
    duty: float = 0.5
    factor: float = 1.0
    value: float | None = None
    label: str = ""
    unit: str = ""          # the unit the scenario wrote the size in ("": the family's SI unit)

    def active(self, t: np.ndarray, dt: float) -> np.ndarray:
        """Boolean mask of active samples: ceil(start/dt) <= k < ceil(stop/dt)."""
        k = np.rint(t / dt).astype(np.int64)
        k0 = math.ceil(self.start_s / dt - 1e-9)
        on = k >= k0
        if math.isfinite(self.stop_s):
            on &= k < math.ceil(self.stop_s / dt - 1e-9)
        return on


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str = ""
    mode: str = "virtual"
    experiment: str | None = None
    duration: float | None = None
    faults: tuple[Fault, ...] = ()
    disturbances: dict = field(default_factory=dict)
    path: str = "<memory>"


def _num(path, fieldname, v, positive=False, allow_inf=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ScenarioError(path, fieldname, f"expected a number, got {v!r}")
    v = float(v)
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise ScenarioError(path, fieldname, f"must be finite, got {v!r}")
    if positive and v <= 0:
        raise ScenarioError(path, fieldname, f"must be > 0, got {v!r}")
    return v


def parse_fault(entry: dict, where: str, path: str, axes=("pitch", "yaw")) -> Fault:
    """Validate one ``[[fault]]`` table; ``where`` is e.g. ``fault[0]``."""
    if not isinstance(entry, dict):
        raise ScenarioError(path, where, "must be a table")
    for key in ("axis", "signal", "type", "start_s"):
        if key not in entry:
            raise ScenarioError(path, f"{where}.{key}", "missing")
    ftype = entry["type"]
    if ftype not in TYPES:
        raise ScenarioError(path, f"{where}.type", f"unknown fault type {ftype!r}; choose one of {sorted(TYPES)}")
    allowed = set(COMMON) | set(TYPES[ftype]) | set(OPTIONAL.get(ftype, ()))
    for key in entry:
        if key not in allowed:
            raise ScenarioError(path, f"{where}.{key}", f"unknown field for a {ftype} fault; allowed: {sorted(allowed)}")
    for key in TYPES[ftype]:
        if key not in entry:
            raise ScenarioError(path, f"{where}.{key}", f"missing (required by type {ftype!r})")
    axis = entry["axis"]
    if axis not in axes:
        raise ScenarioError(path, f"{where}.axis", f"unknown axis {axis!r}; choose one of {list(axes)}")
    signal = entry["signal"]
    if signal not in SIGNALS:
        raise ScenarioError(path, f"{where}.signal", f"unknown signal {signal!r}; choose one of {sorted(SIGNALS)}")
    family = SIGNALS[signal][0]
    units = UNITS[family]
    unit = entry.get("unit", next(iter(units)))
    if unit not in units:
        raise ScenarioError(path, f"{where}.unit", f"unit {unit!r} does not fit signal {signal!r}; use one of {sorted(units)}")
    scale = units[unit]
    start = _num(path, f"{where}.start_s", entry["start_s"])
    if start < 0:
        raise ScenarioError(path, f"{where}.start_s", "must be >= 0")
    stop = _num(path, f"{where}.stop_s", entry.get("stop_s", math.inf), allow_inf=True)
    if stop <= start:
        raise ScenarioError(path, f"{where}.stop_s", f"must be after start_s ({start})")
    kw = {}

    def scaled(key, **how):
        """``entry[key]`` in SI, checked after the unit scaling too (1e308 rev is not finite in rad)."""
        v = _num(path, f"{where}.{key}", entry[key], **how) * scale
        if not math.isfinite(v):
            raise ScenarioError(path, f"{where}.{key}", f"{entry[key]!r} {unit} is not finite in SI units")
        return v

    if "magnitude" in entry:
        kw["magnitude"] = scaled("magnitude")
    if "rate" in entry:
        kw["rate"] = scaled("rate")
    if "sigma" in entry:
        kw["sigma"] = scaled("sigma", positive=True)
    if "period_s" in entry:
        kw["period_s"] = _num(path, f"{where}.period_s", entry["period_s"], positive=True)
    if "duty" in entry:
        d = _num(path, f"{where}.duty", entry["duty"])
        if not 0 < d <= 1:
            raise ScenarioError(path, f"{where}.duty", f"must be in (0, 1], got {d}")
        kw["duty"] = d
    if "factor" in entry:
        kw["factor"] = _num(path, f"{where}.factor", entry["factor"])
    if "value" in entry:
        kw["value"] = scaled("value")
    label = entry.get("label", "")
    if not isinstance(label, str):
        raise ScenarioError(path, f"{where}.label", "must be a string")
    return Fault(axis, signal, ftype, start, stop, label=label, unit=unit, **kw)


def load_scenario(source, axes=("pitch", "yaw")) -> Scenario:
    """Load and validate a scenario TOML file (or an already-built Scenario / dict)."""
    if isinstance(source, Scenario):
        return source
    if isinstance(source, dict):
        data, path = source, "<memory>"
    else:
        path = str(source)
        data = read_toml(source, ScenarioError)
    for key in data:
        if key not in ("scenario", "fault", "disturbances"):
            raise ScenarioError(path, key, "unknown table; expected [scenario], [[fault]], [disturbances]")
    head = data.get("scenario", {})
    if not isinstance(head, dict):
        raise ScenarioError(path, "scenario", "must be a table")
    for key in head:
        if key not in ("name", "description", "mode", "experiment", "duration_s"):
            raise ScenarioError(path, f"scenario.{key}", "unknown field")
    mode = head.get("mode", "virtual")
    if mode not in MODES:
        raise ScenarioError(path, "scenario.mode", f"must be one of {list(MODES)}, got {mode!r}")
    exp = head.get("experiment")
    if exp is not None and not isinstance(exp, str):
        raise ScenarioError(path, "scenario.experiment", "must be a string")
    dur = head.get("duration_s")
    if dur is not None:
        dur = _num(path, "scenario.duration_s", dur, positive=True)
    raw = data.get("fault", [])
    if not isinstance(raw, list):
        raise ScenarioError(path, "fault", "use [[fault]] (an array of tables)")
    faults = tuple(parse_fault(e, f"fault[{i}]", path, axes) for i, e in enumerate(raw))
    dist = data.get("disturbances", {})
    if not isinstance(dist, dict):
        raise ScenarioError(path, "disturbances", "must be a table")
    for key, value in dist.items():
        if key == "enabled":
            if not isinstance(value, bool):
                raise ScenarioError(path, "disturbances.enabled", "must be true or false")
        elif key not in DISTURBANCE_KEYS:
            raise ScenarioError(path, f"disturbances.{key}", f"unknown; allowed: enabled, {', '.join(DISTURBANCE_KEYS)}")
    name = head.get("name", Path(path).stem)
    return Scenario(str(name), str(head.get("description", "")), mode, exp, dur, faults, dict(dist), path)


@dataclass
class Channel:
    """Per-sample fault arrays for one (axis, signal)."""

    offset: np.ndarray
    scale: np.ndarray
    hold: np.ndarray

    @classmethod
    def zeros(cls, n: int) -> "Channel":
        return cls(np.zeros(n), np.zeros(n), np.zeros(n, bool))

    @property
    def any(self) -> bool:
        return bool(self.hold.any() or np.any(self.offset) or np.any(self.scale))


def _rng(seed: int, name: str) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(name.encode())])


def channels(scenario: Scenario | None, t: np.ndarray, dt: float, seed: int) -> dict:
    """``{(axis, signal): Channel}`` for every faulted signal, on grid ``t``."""
    out: dict = {}
    if scenario is None:
        return out
    for i, f in enumerate(scenario.faults):
        ch = out.setdefault((f.axis, f.signal), Channel.zeros(t.size))
        on = f.active(t, dt)
        if f.type == "bias":
            ch.offset[on] += f.magnitude
        elif f.type == "drift":
            ch.offset[on] += f.rate * (t[on] - f.start_s)
        elif f.type == "noise":
            ch.offset[on] += f.sigma * _rng(seed, f"fault.{i}").standard_normal(int(on.sum()))
        elif f.type == "intermittent":
            phase = np.mod(t - f.start_s, f.period_s) / f.period_s
            ch.offset[on & (phase < f.duty)] += f.magnitude
        elif f.type == "scale":
            ch.scale[on] += f.factor - 1.0
        elif f.type == "stuck":
            if f.value is None:
                ch.hold |= on
            else:
                ch.scale[on] += -1.0
                ch.offset[on] += f.value
    return out


def apply(x: np.ndarray, ch: Channel | None) -> np.ndarray:
    """Faulty reading from clean ``x``: the value at the start of each hold
    run while held, ``(1 + scale) x + offset`` elsewhere."""
    if ch is None:
        return x
    y = (1.0 + ch.scale) * x + ch.offset
    if ch.hold.any():
        idx = np.arange(x.size)
        starts = np.where(ch.hold & ~np.r_[False, ch.hold[:-1]], idx, 0)
        first = np.maximum.accumulate(starts)
        y = np.where(ch.hold, x[first], y)
    return y
