"""CAN bus logs (Vector BLF, ASC) through python-can's readers, decoded
with the generated DBC (cantools; the frame layout of docs/frames.md).

Each frame is checked as the FDI node checks it (length, CRC-8 over the id
and the data, :class:`sim_harness.verify.transports.codec.CanCodec`); a
frame that fails is dropped and counted, a frame of an id the layout does
not know (other bus traffic) is skipped. The 16-bit sample numbers are
unwrapped, and one log row is made per sample for which every axis's whole
input vector arrived (CAN FD: one frame per axis; classic: one value per
frame): ``time`` (s from the first row, the arrival of the sample's last
input frame) and ``<axis>.<reading>`` in the log format's names (the FDI's
raw readings: ``pitch.i_meas_1_raw``, ``pitch.theta``, ...). The FDI's own
outputs on the bus (``FDI_OUTPUT_*``) become ``<axis>.<residual>`` and
``<axis>.status_<bank>`` when every row has them.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from codegen.c.frame_layer import render_dbc
from codegen.config import load_config
from sim_harness.sim.errors import LogError
from sim_harness.sim.log import SimLog
from sim_harness.verify.reference import LOG_COLUMNS
from sim_harness.verify.transports.codec import CanCodec

#: suffix -> python-can reader class name
CAN_READERS = {"blf": "BLFReader", "asc": "ASCReader"}


def frame_codec(config=None, dbc=None):
    """The :class:`CanCodec` of ``config``'s ``[frames]``, decoding with the DBC
    file ``dbc`` (default: the one the generator renders for that layout); a
    DBC that lacks a message of the layout, or gives it another length, is refused."""
    spec = load_config(config).required("frames")
    if dbc is None:
        text = render_dbc(spec)
        where = f"{spec.name}.dbc (rendered from [frames])"
    else:
        where = str(dbc)
        try:
            text = Path(dbc).read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise LogError(dbc, "<file>", f"cannot read the DBC ({exc})") from None
    try:
        codec = CanCodec(spec, text)
    except Exception as exc:        # cantools: a parse error of its own kind
        raise LogError(where, "<syntax>", f"not a DBC database ({exc})") from None
    for msg in spec.can_messages():
        try:
            found = codec.db.get_message_by_frame_id(msg.frame_id)
        except KeyError:
            raise LogError(where, f"message 0x{msg.frame_id:X}", f"{msg.name} of the frame layout is missing") from None
        if found.length != msg.length:
            raise LogError(where, f"message 0x{msg.frame_id:X}", f"{found.length} bytes; the layout has "
                                                                 f"{msg.length}")
    return codec


class _Unwrap:
    """16-bit sample numbers -> a count that keeps increasing across wraps."""

    def __init__(self):
        self.base, self.last = 0, None

    def __call__(self, raw):
        if self.last is not None and raw < self.last - 0x8000:
            self.base += 0x10000
        elif self.last is not None and raw > self.last + 0x8000:    # a late frame from before a wrap
            return self.base - 0x10000 + raw
        self.last = raw
        return self.base + raw


def read_can(path, fmt, config=None, dbc=None):
    """A :class:`~sim_harness.sim.log.SimLog` of a BLF or ASC bus log (module docstring)."""
    import can  # lazy: python-can's interfaces load at import

    codec = frame_codec(config, dbc)
    spec = codec.spec
    n_axes = spec.n_axes
    width = {"input": len(spec.inputs), "output": len(spec.output_values)}
    rows = {"input": {}, "output": {}}        # sample -> (values (axes, width), arrival time)
    unwrap = {"input": _Unwrap(), "output": _Unwrap()}
    counts = {"frames": 0, "skipped": 0}
    path = Path(path)
    if not path.is_file():
        raise LogError(path, "<file>", "no such file" if not path.exists() else "not a file")
    reader_cls = getattr(can, CAN_READERS[fmt])
    try:
        with reader_cls(str(path)) as reader:
            for msg in reader:
                if msg.is_error_frame or msg.is_remote_frame:
                    continue
                counts["frames"] += 1
                status, layout, sig = codec.decode(msg.arbitration_id, bytes(msg.data))
                if layout is None or layout.kind not in rows:
                    counts["skipped"] += 1
                    continue
                if status != "rx_ok":
                    counts[status] = counts.get(status, 0) + 1
                    continue
                sample = unwrap[layout.kind](int(sig["sample"]))
                vals, _ = rows[layout.kind].setdefault(sample, (np.full((n_axes, width[layout.kind]), np.nan), 0.0))
                if layout.fd:
                    vals[layout.axis] = [sig[n] for n, _ in layout.values]
                else:
                    k = int(sig["mux"])
                    vals[layout.axis, k] = sig[layout.values[k][0]]
                rows[layout.kind][sample] = (vals, max(rows[layout.kind][sample][1], float(msg.timestamp)))
    except LogError:
        raise
    except Exception as exc:        # python-can: struct errors, bad headers, a truncated file
        raise LogError(path, "<file>", f"not a readable {fmt.upper()} log ({type(exc).__name__}: {exc})") from None
    complete = sorted(s for s, (v, _) in rows["input"].items() if np.isfinite(v).all())
    if not complete:
        raise LogError(path, "<data>", f"no complete FDI input sample among {counts['frames']} frames "
                                       f"(ids of the layout: {', '.join(hex(m.frame_id) for m in spec.can_messages())})")
    incomplete = len(rows["input"]) - len(complete)
    times = np.array([rows["input"][s][1] for s in complete])
    cols = {"time": times - times[0]}
    for a, axis in enumerate(spec.axes):
        for j, name in enumerate(spec.inputs):
            cols[f"{axis}.{LOG_COLUMNS.get(name, name)}"] = np.array([rows["input"][s][0][a, j] for s in complete])
    outputs = [rows["output"].get(s) for s in complete]
    whole = [o is not None and bool(np.isfinite(o[0]).all()) for o in outputs]
    have_outputs = all(whole)
    if have_outputs:
        for a, axis in enumerate(spec.axes):
            for j, (name, ctype) in enumerate(spec.output_values):
                v = np.array([o[0][a, j] for o in outputs])
                cols[f"{axis}.{name}"] = v.astype(np.uint32) if ctype == "uint32_t" else v
    elif rows["output"]:
        warnings.warn(f"{path}: FDI outputs for {sum(whole)} of {len(complete)} samples: "
                      "not kept (replay compares only a complete record)")
    rejected = {k: v for k, v in counts.items() if k not in ("frames", "skipped")}
    if rejected or incomplete:
        warnings.warn(f"{path}: {sum(rejected.values())} frames rejected ({rejected}), {incomplete} samples "
                      "incomplete: left out")
    meta = {"source": str(path), "format": fmt, "axes": list(spec.axes), "start_timestamp": float(times[0]),
            "can": dict(counts, incomplete_samples=incomplete, first_sample=int(complete[0]))}
    return SimLog(cols, meta)
