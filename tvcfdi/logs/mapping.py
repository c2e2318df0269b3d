"""A bench's column names and units -> the signals the FDI and the
identification read (docs/log-format.md, "Bench logs").

A mapping file (TOML)::

    [time]
    column = "t_ms"          # the log's time column
    unit = "ms"              # s (default), ms, us, ns

    [meta]                   # optional: log metadata, e.g. the identification test
    experiment = "ident_current_loop"

    [columns]
    "I_mot1 [mA]" = { signal = "pitch.i_meas_1_raw", unit = "mA" }
    "enc"         = { signal = "pitch.theta", unit = "deg" }
    "pot_V"       = { signal = "pitch.y_a_raw", gain = 0.008 }   # m per V, no unit conversion

Each entry maps one column of the log to a signal ``<axis>.<name>`` of the
log format (:data:`sim_harness.sim.log.SIGNALS`, or a model's input name
for a ``tvcfdi generate`` firmware). ``value = gain * factor(unit) * x +
offset``: ``unit`` must have the dimension of the signal's SI unit (its
factor from :data:`UNITS`), ``gain`` (default 1) and ``offset`` (default 0,
SI) are a calibration. Columns the file does not name are left out.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sim_harness.sim.errors import LogError, read_toml
from sim_harness.sim.log import SimLog, unit_of

#: unit -> (SI unit, factor): the units a mapping may name
UNITS = {
    "s": ("s", 1.0), "ms": ("s", 1e-3), "us": ("s", 1e-6), "ns": ("s", 1e-9),
    "A": ("A", 1.0), "mA": ("A", 1e-3),
    "rad": ("rad", 1.0), "mrad": ("rad", 1e-3), "urad": ("rad", 1e-6), "deg": ("rad", math.pi / 180),
    "rev": ("rad", 2 * math.pi),
    "m": ("m", 1.0), "cm": ("m", 1e-2), "mm": ("m", 1e-3), "um": ("m", 1e-6),
    "rad/s": ("rad/s", 1.0), "deg/s": ("rad/s", math.pi / 180), "rpm": ("rad/s", 2 * math.pi / 60),
    "rev/s": ("rad/s", 2 * math.pi),
    "V": ("V", 1.0), "mV": ("V", 1e-3),
    "N": ("N", 1.0), "kN": ("N", 1e3),
    "N m": ("N m", 1.0), "Nm": ("N m", 1.0), "mN m": ("N m", 1e-3),
    "count": ("count", 1.0), "bool": ("bool", 1.0),
}


def si_factor(unit, signal, where, path):
    """Factor from ``unit`` to the SI unit of ``signal``; :class:`LogError` if
    the unit is unknown or of another dimension."""
    if unit not in UNITS:
        raise LogError(path, where, f"unknown unit {unit!r}; known: {', '.join(UNITS)}")
    si, factor = UNITS[unit]
    want = unit_of(signal)
    if want and si != want:
        raise LogError(path, where, f"unit {unit!r} is a {si} unit; {signal} is in {want}")
    return factor


@dataclass(frozen=True)
class ColumnMap:
    column: str
    signal: str
    factor: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class Mapping:
    """A parsed mapping file (see the module docstring)."""

    path: Path
    time: ColumnMap
    columns: tuple
    meta: dict = field(default_factory=dict)

    @property
    def source_columns(self):
        return [self.time.column] + [c.column for c in self.columns]

    def apply(self, columns, units=None, source="", meta=None):
        """A :class:`~sim_harness.sim.log.SimLog` of the mapped signals from a
        table ``{column: array}`` of ``source`` (a missing column raises
        :class:`LogError` naming the log and the mapping); ``units``: the
        columns' own units where the file states them (an MDF4 channel's): a
        mapping entry without a unit then converts from it."""
        missing = [c for c in self.source_columns if c not in columns]
        if missing:
            raise LogError(source, f"column {missing[0]!r}",
                           f"not in the log (mapping {self.path}); the log's columns: "
                           f"{', '.join(list(columns)[:12])}{', ...' if len(columns) > 12 else ''}")
        out = {"time": np.asarray(columns[self.time.column], float) * self.time.factor}
        for c in self.columns:
            x = np.asarray(columns[c.column], float)
            factor = c.factor
            if c.factor is None:      # no unit in the mapping: the file's own, if any
                own = (units or {}).get(c.column) or ""
                factor = si_factor(own, c.signal, f"[columns].{c.column!r}", self.path) if own else 1.0
            value = factor * x + c.offset
            unit = unit_of(c.signal)
            out[c.signal] = (value != 0) if unit == "bool" else (np.rint(value).astype(np.int64) if unit == "count"
                                                               else value)
        return SimLog(out, dict(meta or {}, **self.meta, axes=axes_of(out)))


def axes_of(columns):
    """Axes named by ``<axis>.<signal>`` columns, in order of first appearance."""
    out = []
    for name in columns:
        axis, dot, _ = name.partition(".")
        if dot and axis not in out:
            out.append(axis)
    return out


def _number(value, where, path):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise LogError(path, where, f"{value!r} is not a finite number")
    return float(value)


def load_mapping(path):
    """Read and check a mapping file; every error names the file and the key."""
    path = Path(path)
    data = read_toml(path, LogError)
    unknown = sorted(set(data) - {"time", "columns", "meta"})
    if unknown:
        raise LogError(path, unknown[0], "unknown table; a mapping has [time], [columns] and [meta]")
    tab = data.get("time", {"column": "time"})
    if not isinstance(tab, dict) or not isinstance(tab.get("column"), str):
        raise LogError(path, "time.column", "missing or not a string: the log's time column")
    bad = sorted(set(tab) - {"column", "unit"})
    if bad:
        raise LogError(path, f"time.{bad[0]}", "unknown key; [time] has column and unit")
    time = ColumnMap(tab["column"], "time", si_factor(tab.get("unit", "s"), "time", "time.unit", path))
    cols = data.get("columns")
    if not isinstance(cols, dict) or not cols:
        raise LogError(path, "columns", "missing or empty: one entry per log column to read")
    entries, signals = [], {}
    for name, spec in cols.items():
        where = f"columns.{name!r}"
        if not isinstance(spec, dict):
            raise LogError(path, where, "expected a table such as { signal = \"pitch.i_meas_1_raw\", unit = \"A\" }")
        bad = sorted(set(spec) - {"signal", "unit", "gain", "offset"})
        if bad:
            raise LogError(path, f"{where}.{bad[0]}", "unknown key; an entry has signal, unit, gain, offset")
        signal = spec.get("signal")
        if not isinstance(signal, str) or "." not in signal or signal.startswith(".") or signal.endswith("."):
            raise LogError(path, f"{where}.signal", f"{signal!r} is not a signal name <axis>.<name>, "
                                                    "e.g. pitch.i_meas_1_raw")
        if signal in signals:
            raise LogError(path, f"{where}.signal", f"{signal} is already mapped from {signals[signal]!r}")
        signals[signal] = name
        gain = _number(spec.get("gain", 1.0), f"{where}.gain", path)
        offset = _number(spec.get("offset", 0.0), f"{where}.offset", path)
        if "unit" in spec:
            if not isinstance(spec["unit"], str):
                raise LogError(path, f"{where}.unit", f"{spec['unit']!r} is not a unit name")
            factor = gain * si_factor(spec["unit"], signal, f"{where}.unit", path)
        else:
            factor = gain if "gain" in spec else None     # None: the log's own unit, if it states one
        entries.append(ColumnMap(name, signal, factor, offset))
    meta = data.get("meta", {})
    if not isinstance(meta, dict):
        raise LogError(path, "meta", "expected a table")
    return Mapping(path, time, tuple(entries), dict(meta))
