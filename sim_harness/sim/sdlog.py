"""The Teensy sketch's SD-card log: the binary format (docs/sd-log.md), its
reader and a writer.

A file is one header (a whole number of 512-byte blocks) and fixed-size
records, all little-endian::

    header   magic "TVCFDISD" | version u16 | header_bytes u16 | record_bytes u16 | n_fields u16
             | period_us u32 | records_per_step u16 | reserved u16 | name[48] | digest[64] | axes[64]
             | n_fields x field (name[96] | unit[16] | type u8 | reserved[7] | scale f64 | offset f64)
             | zero padding | CRC-32 u32 (last 4 bytes: over every byte before)
    record   sync u16 0x5AA5 | flags u16 | seq u32 | t_us u32 | values (the fields, in order) | CRC-32 u32

The CRC is CRC-32/ISO-HDLC (:func:`zlib.crc32`). ``seq`` counts records
from the start of the file (+1 each; a jump is records the board dropped
when the SD card fell behind its RAM ring buffer); ``flags`` bit 0: the FDI
stepped on this record; bit 1: link mode (the FDI was driven over the frame
link, docs/sketch.md); bit 2: records were dropped just before this one.

A field's value in SI is ``raw * scale + offset`` for the integer types and
the stored float32 itself (scale 1, offset 0) for ``f32``. The reader
returns a :class:`~sim_harness.sim.log.SimLog` as :func:`~sim_harness.sim.log.load_log`
does: ``time`` (s, ``seq * period``), ``tick`` (flags bit 0), ``seq``,
``t_us`` and one column per field, named in the header (``pitch.i_meas_1_raw``,
``pitch.r1_PS``, ``pitch.fault.power_unit``, ...). A record whose sync word
or CRC is wrong (a torn write) is left out and counted in
``log.meta["sd_log"]``; a partial last record too.

This module imports nothing of the generator: the layout is plain data
(:class:`Field`), written in the sketch by :mod:`codegen.c.sketch`.
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import LogError
from .files import write_atomic
from .log import SimLog

MAGIC = b"TVCFDISD"
VERSION = 1
BLOCK = 512
SYNC = 0x5AA5
RECORD_HEAD = struct.Struct("<HHII")        # sync, flags, seq, t_us
HEAD = struct.Struct("<8sHHHHIHH48s64s64s")
FIELD = struct.Struct("<96s16sB7xdd")
CRC = 4
FLAG_STEP, FLAG_LINK, FLAG_DROPPED = 1, 2, 4
#: field type code -> (name, numpy little-endian dtype)
TYPES = {1: ("f32", "<f4"), 2: ("u32", "<u4"), 3: ("i32", "<i4"), 4: ("u8", "u1")}
TYPE_CODES = {name: code for code, (name, _) in TYPES.items()}


@dataclass(frozen=True)
class Field:
    """One value of every record: log column ``name``, ``unit``, storage
    ``type`` (f32, u32, i32, u8) and, for the integer types, SI = raw *
    ``scale`` + ``offset``."""

    name: str
    unit: str
    type: str
    scale: float = 1.0
    offset: float = 0.0

    @property
    def dtype(self):
        return TYPES[TYPE_CODES[self.type]][1]

    @property
    def size(self):
        return np.dtype(self.dtype).itemsize


def record_bytes(fields):
    return RECORD_HEAD.size + sum(f.size for f in fields) + CRC


def header_bytes(n_fields):
    """Header size: the fixed part, the field table and the CRC, in 512-byte blocks."""
    n = HEAD.size + n_fields * FIELD.size + CRC
    return -(-n // BLOCK) * BLOCK


def _text(value, size, what, nul=True):
    raw = value.encode("ascii")
    if len(raw) > size - nul:
        raise ValueError(f"{what} {value!r}: at most {size - nul} ASCII characters")
    return raw


def pack_header(fields, period_us, records_per_step, name="", digest="", axes=()):
    """The header bytes of a layout (the C sketch writes the same bytes)."""
    for f in fields:
        if f.type not in TYPE_CODES:
            raise ValueError(f"field {f.name}: type {f.type!r}, not one of {list(TYPE_CODES)}")
        if f.type == "f32" and (f.scale, f.offset) != (1.0, 0.0):
            raise ValueError(f"field {f.name}: an f32 field is stored in SI (scale 1, offset 0)")
    size = header_bytes(len(fields))
    out = bytearray(HEAD.pack(MAGIC, VERSION, size, record_bytes(fields), len(fields), int(period_us),
                              int(records_per_step), 0, _text(name, 48, "name"), _text(digest, 64, "digest", nul=False),
                              _text(",".join(axes), 64, "axes")))
    for f in fields:
        out += FIELD.pack(_text(f.name, 96, "field name"), _text(f.unit, 16, "unit"), TYPE_CODES[f.type],
                          float(f.scale), float(f.offset))
    out += bytes(size - CRC - len(out))
    out += struct.pack("<I", zlib.crc32(out))
    return bytes(out)


def record_dtype(fields):
    """numpy structured dtype of one record."""
    return np.dtype([("sync", "<u2"), ("flags", "<u2"), ("seq", "<u4"), ("t_us", "<u4")]
                    + [(f"v{k}", f.dtype) for k, f in enumerate(fields)] + [("crc", "<u4")])


def write_sd_log(path, columns, fields, period_us, records_per_step, *, flags=None, name="", digest="", axes=()):
    """Write ``columns`` ({field name: array}, one row per record) as an SD
    log; ``flags`` per row (default: the step bit on every
    ``records_per_step``-th row from the first). Through a temporary file
    renamed over ``path`` when complete."""
    path = Path(path)
    n = len(next(iter(columns.values()))) if columns else 0
    missing = [f.name for f in fields if f.name not in columns]
    if missing:
        raise ValueError(f"no column for the fields {missing}")
    dt = record_dtype(fields)
    rec = np.zeros(n, dt)
    rec["sync"] = SYNC
    rec["seq"] = np.arange(n, dtype=np.uint32)
    rec["t_us"] = (np.arange(n, dtype=np.uint64) * int(period_us)).astype(np.uint32)
    if flags is None:
        flags = np.where(np.arange(n) % int(records_per_step) == 0, FLAG_STEP, 0)
    rec["flags"] = np.asarray(flags, np.uint16)
    for k, f in enumerate(fields):
        v = np.asarray(columns[f.name])
        if f.type == "f32":
            rec[f"v{k}"] = v.astype(np.float32)
        else:
            raw = v if (f.scale, f.offset) == (1.0, 0.0) else np.rint((np.asarray(v, float) - f.offset) / f.scale)
            rec[f"v{k}"] = np.asarray(raw).astype(np.int64).astype(f.dtype)
    body = rec.tobytes()
    size = dt.itemsize
    crcs = np.array([zlib.crc32(body[i * size:(i + 1) * size - CRC]) for i in range(n)], np.uint32)
    rec["crc"] = crcs
    head = pack_header(fields, period_us, records_per_step, name, digest, axes)
    return write_atomic(path, lambda tmp: tmp.write_bytes(head + rec.tobytes()))


@dataclass(frozen=True)
class Header:
    fields: tuple
    period_us: int
    records_per_step: int
    header_bytes: int
    record_bytes: int
    name: str
    digest: str
    axes: tuple


def _str(raw):
    return raw.split(b"\0", 1)[0].decode("ascii", errors="replace")


def read_header(data, path="<bytes>"):
    """The :class:`Header` of an SD log's bytes; :class:`LogError` names what is wrong."""
    if len(data) < HEAD.size:
        raise LogError(path, "header", f"{len(data)} bytes: shorter than a header ({HEAD.size})")
    magic, version, hbytes, rbytes, nf, period, per_step, _, name, digest, axes = HEAD.unpack_from(data)
    if magic != MAGIC:
        raise LogError(path, "header", f"magic {magic!r}, not {MAGIC!r}: not a tvcfdi SD log (docs/sd-log.md)")
    if version != VERSION:
        raise LogError(path, "header.version", f"{version}; this reader knows version {VERSION}")
    if hbytes != header_bytes(nf) or len(data) < hbytes:
        raise LogError(path, "header.header_bytes", f"{hbytes} for {nf} fields (expected {header_bytes(nf)}) "
                                                    f"in a file of {len(data)} bytes")
    if zlib.crc32(data[:hbytes - CRC]) != struct.unpack_from("<I", data, hbytes - CRC)[0]:
        raise LogError(path, "header.crc", "CRC-32 of the header does not match: corrupt header")
    fields = []
    for k in range(nf):
        fname, unit, code, scale, offset = FIELD.unpack_from(data, HEAD.size + k * FIELD.size)
        if code not in TYPES:
            raise LogError(path, f"header.field[{k}]", f"type code {code} unknown")
        fields.append(Field(_str(fname), _str(unit), TYPES[code][0], scale, offset))
    if rbytes != record_bytes(fields):
        raise LogError(path, "header.record_bytes", f"{rbytes}; the fields make {record_bytes(fields)}")
    if period == 0 or per_step == 0:
        raise LogError(path, "header.period_us", "period and records per step must be positive")
    return Header(tuple(fields), period, per_step, hbytes, rbytes, _str(name), _str(digest),
                  tuple(a for a in _str(axes).split(",") if a))


def read_sd_log(path) -> SimLog:
    """Read an SD log (docs/sd-log.md) into a :class:`~sim_harness.sim.log.SimLog`."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise LogError(path, "<file>", exc.strerror or str(exc)) from None
    head = read_header(data, path)
    body = memoryview(data)[head.header_bytes:]
    n = len(body) // head.record_bytes
    partial = len(body) - n * head.record_bytes
    dt = record_dtype(head.fields)
    rec = np.frombuffer(body[:n * head.record_bytes], dt)
    size = head.record_bytes
    crc_ok = np.array([zlib.crc32(body[i * size:(i + 1) * size - CRC]) for i in range(n)], np.uint32) == rec["crc"]
    ok = crc_ok & (rec["sync"] == SYNC)
    good = rec[ok]
    if good.size == 0:
        raise LogError(path, "records", f"no valid record ({n} records, {partial} trailing bytes)")
    seq = good["seq"].astype(np.int64)
    if np.any(np.diff(seq) <= 0):
        raise LogError(path, "records.seq", "sequence numbers do not increase: records of two runs mixed")
    period = head.period_us * 1e-6
    cols = {"time": seq * period, "tick": (good["flags"] & FLAG_STEP).astype(bool), "seq": seq,
            "t_us": good["t_us"].astype(np.int64)}
    for k, f in enumerate(head.fields):
        v = good[f"v{k}"]
        if f.type == "f32":
            cols[f.name] = v.astype(np.float64)
        elif f.unit == "bool":
            cols[f.name] = v.astype(bool)
        elif (f.scale, f.offset) == (1.0, 0.0):
            cols[f.name] = v.astype(np.int64)
        else:
            cols[f.name] = v.astype(np.float64) * f.scale + f.offset
    gaps = int(np.count_nonzero(np.diff(seq) > 1))
    meta = {"format": "teensy-sd", "config_name": head.name, "digest": head.digest, "axes": list(head.axes),
            "log_period_s": period, "sample_period_s": period * head.records_per_step,
            "units": {f.name: f.unit for f in head.fields},
            "sd_log": {"records": int(good.size), "bad_records": int(n - good.size), "trailing_bytes": partial,
                       "gaps": gaps, "missing_records": int(seq[-1] - seq[0] + 1 - good.size),
                       "link_records": int(np.count_nonzero(good["flags"] & FLAG_LINK))}}
    return SimLog(cols, meta)
