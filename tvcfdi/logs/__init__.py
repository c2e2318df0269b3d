"""Bench and twin logs in, one log object out: :func:`read_log` returns the
:class:`sim_harness.sim.log.SimLog` that ``sim_harness.load_log`` returns,
whatever wrote the file (docs/log-format.md).

The readers are a registry (:data:`READERS`, one :class:`Reader` each): the
name is the value of ``--format``, the suffixes choose one for ``--format
auto``. ``parquet`` (the native format), ``npz`` and ``csv`` are the twin's
own files (``sim_harness.sim.log``; a plain CSV with its header on the first
line too); ``mdf4`` a DAQ's ASAM MDF4 (:mod:`tvcfdi.logs.mdf`); ``blf`` and
``asc`` CAN bus logs decoded with the generated DBC (:mod:`tvcfdi.logs.can`);
``teensy`` the sketch's SD-card log (:mod:`sim_harness.sim.sdlog`).
A mapping file (``--mapping``, :mod:`tvcfdi.logs.mapping`) renames and
converts a bench's columns (CSV, Parquet, MDF4).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from sim_harness.sim.errors import LogError
from sim_harness.sim.log import load_log
from sim_harness.sim.sdlog import read_sd_log
from tvcfdi.logs.can import read_can
from tvcfdi.logs.mapping import load_mapping
from tvcfdi.logs.mdf import read_mdf


@dataclass(frozen=True)
class Options:
    """What a reader may need besides the path: a bench mapping, the bench
    configuration (its ``[frames]`` layout) and a DBC file for CAN logs."""

    mapping: object = None      # tvcfdi.logs.mapping.Mapping
    config: str | None = None
    dbc: str | None = None


@dataclass(frozen=True)
class Reader:
    name: str                   # the --format value
    suffixes: tuple             # chosen by --format auto
    read: Callable              # (path, Options) -> SimLog
    what: str
    mapped: bool = True         # takes --mapping


def _native(path, opts):
    log = load_log(path)
    if opts.mapping is None:
        return log
    return opts.mapping.apply(log.columns, None, path, log.meta)


READERS = {r.name: r for r in (
    Reader("parquet", (".parquet", ".pq"), _native, "Parquet, the native log (units in the schema)"),
    Reader("csv", (".csv",), _native, "CSV: the twin's, or a bench's with its header on the first line"),
    Reader("npz", (".npz",), lambda p, o: load_log(p), "numpy archive written by the twin", mapped=False),
    Reader("mdf4", (".mf4", ".mdf"), lambda p, o: read_mdf(p, o.mapping), "ASAM MDF4 (asammdf)"),
    Reader("blf", (".blf",), lambda p, o: read_can(p, "blf", o.config, o.dbc),
           "Vector BLF CAN log, decoded with the generated DBC", mapped=False),
    Reader("asc", (".asc",), lambda p, o: read_can(p, "asc", o.config, o.dbc),
           "Vector ASC CAN log, decoded with the generated DBC", mapped=False),
    Reader("teensy", (".bin",), lambda p, o: read_sd_log(p),
           "the Teensy sketch's SD log (docs/sd-log.md; the twin writes it with simulate --format teensy)",
           mapped=False),
)}
FORMATS = ("auto", *READERS)


def reader_for(path, fmt="auto"):
    """The :class:`Reader` of ``fmt``, or by ``path``'s suffix for ``auto``."""
    if fmt != "auto":
        if fmt not in READERS:
            raise LogError(path, "--format", f"unknown format {fmt!r}; one of {', '.join(FORMATS)}")
        return READERS[fmt]
    suffix = Path(path).suffix.lower()
    for r in READERS.values():
        if suffix in r.suffixes:
            return r
    known = ", ".join(s for r in READERS.values() for s in r.suffixes)
    raise LogError(path, "--format", f"cannot tell the format from the suffix {suffix!r} (known: {known}); "
                                     "give --format")


def read_log(path, fmt="auto", mapping=None, config=None, dbc=None):
    """The :class:`~sim_harness.sim.log.SimLog` of ``path``; ``mapping``: a
    mapping file's path (or a loaded one). :class:`LogError` names the file
    and the field, line or column that is wrong."""
    reader = reader_for(path, fmt)
    if isinstance(mapping, (str, Path)):
        mapping = load_mapping(mapping)
    if mapping is not None and not reader.mapped:
        raise LogError(path, "--mapping", f"a {reader.name} log names its signals itself; no mapping applies")
    return reader.read(Path(path), Options(mapping, config, dbc))


def add_arguments(parser):
    """``--format``, ``--mapping`` and ``--dbc`` of the commands that read logs."""
    parser.add_argument("--format", choices=FORMATS, default="auto",
                        help="log format (default: from the suffix): "
                             + "; ".join(f"{r.name} {'/'.join(r.suffixes)}" for r in READERS.values()))
    parser.add_argument("--mapping", help="TOML file mapping a bench's column names and units to the log "
                                          "signals (docs/log-format.md, Bench logs)")
    parser.add_argument("--dbc", help="CAN logs: the DBC to decode with (default: the one generated from "
                                      "the configuration's [frames])")
