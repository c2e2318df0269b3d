"""ASAM MDF4 logs (a DAQ's ``.mf4``) through ``asammdf``.

Every channel is read with its unit. Channels of different groups (rasters)
are brought onto the time base of the fastest channel read by a zero-order
hold (the last sample at or before each instant: what a controller sampling
at that rate would have seen). Without a mapping, channel names must be the
log format's ``<axis>.<signal>`` names and their units are converted to SI
(:data:`tvcfdi.logs.mapping.UNITS`); with one, the mapping picks and
converts them (:mod:`tvcfdi.logs.mapping`).
"""
from __future__ import annotations

import numpy as np

from sim_harness.sim.errors import LogError
from sim_harness.sim.log import SimLog
from tvcfdi.logs.mapping import axes_of, si_factor


def _channels(mdf):
    """``{name: (group, index)}`` of every non-master channel (first occurrence of a name)."""
    out = {}
    for g, group in enumerate(mdf.groups):
        master = mdf.masters_db.get(g)
        for c, ch in enumerate(group.channels):
            if c != master and ch.name not in out:
                out[ch.name] = (g, c)
    return out


def _hold(t_from, x, t_to):
    """Zero-order hold of samples ``x`` at ``t_from`` onto ``t_to`` (first sample before the start)."""
    k = np.searchsorted(t_from, t_to, side="right") - 1
    return x[np.clip(k, 0, x.size - 1)]


def read_mdf(path, mapping=None):
    """A :class:`~sim_harness.sim.log.SimLog` of an MDF4 file (module docstring)."""
    from asammdf import MDF  # lazy: asammdf loads pandas and numexpr

    try:
        mdf = MDF(str(path))
    except FileNotFoundError:
        raise LogError(path, "<file>", "no such file") from None
    except Exception as exc:    # asammdf: MdfException and struct/value errors on a damaged file
        raise LogError(path, "<file>", f"not a readable ASAM MDF file ({exc})") from None
    try:
        where = _channels(mdf)
        wanted = [c.column for c in mapping.columns] if mapping else list(where)
        if mapping and mapping.time.column not in ("time", *where):
            raise LogError(path, f"channel {mapping.time.column!r}", "not in the file (mapping "
                                                                      f"{mapping.path}); time is each group's master")
        missing = [n for n in wanted if n not in where]
        if missing:
            raise LogError(path, f"channel {missing[0]!r}", f"not in the file (mapping {mapping.path}); its "
                                                             f"channels: {', '.join(list(where)[:12])}")
        signals = {}
        for name in wanted:
            g, c = where[name]
            sig = mdf.get(name, group=g, index=c)
            x = np.asarray(sig.samples)
            if x.dtype.kind not in "fiub" or x.ndim != 1:
                raise LogError(path, f"channel {name!r}", f"samples of type {x.dtype} are not numbers")
            signals[name] = (np.asarray(sig.timestamps, float), x.astype(float), sig.unit or "")
    finally:
        mdf.close()
    if not signals:
        raise LogError(path, "<data>", "no channels")
    base = max(signals.values(), key=lambda s: s[0].size)[0]
    if base.size == 0:
        raise LogError(path, "<data>", "no samples")
    table = {n: _hold(t, x, base) for n, (t, x, _) in signals.items()}
    units = {n: u for n, (_, _, u) in signals.items()}
    meta = {"source": str(path), "format": "mdf4"}
    if mapping is not None:
        table[mapping.time.column] = base / mapping.time.factor
        return mapping.apply(table, units, path, meta)
    cols = {"time": base}
    for name, x in table.items():
        unit = units[name]
        cols[name] = x * (si_factor(unit, name, f"channel {name!r}", path) if unit else 1.0)
    return SimLog(cols, dict(meta, axes=axes_of(cols)))
