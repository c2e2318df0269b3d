"""The harness's side of the frames: CAN messages through ``cantools`` (the
generated DBC), serial frames through ``cobs`` and ``crccheck``; the rolling
sequence check and the frame statistics, counted the same way as the C node
(:data:`codegen.c.frame_layer.STAT_NAMES`).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

import cantools
import numpy as np
from cobs import cobs
from crccheck.crc import Crc8SaeJ1850, Crc16CcittFalse

from codegen.config.frames import CAN_COMMANDS, SERIAL_CRC, SERIAL_HEADER, STAT_NAMES


class FrameStats:
    """Counters by name (rx_ok, rejections by reason, rx_lost, tx_frames, ...)."""

    def __init__(self, counts=None):
        self.counts = dict.fromkeys(STAT_NAMES, 0)
        if counts is not None:
            self.counts.update(counts)

    def add(self, name, n=1):
        self.counts[name] += n

    @property
    def rejected(self):
        return {k: v for k, v in self.counts.items()
                if k not in ("rx_ok", "rx_lost", "tx_frames", "samples", "rx_incomplete") and v}

    def __getitem__(self, name):
        return self.counts[name]

    def __str__(self):
        c = self.counts
        rej = ", ".join(f"{k[3:]} {v}" for k, v in self.rejected.items()) or "none"
        return (f"sent {c['tx_frames']}, received {c['rx_ok']}, rejected: {rej}, lost {c['rx_lost']}, "
                f"incomplete {c['rx_incomplete']}, samples {c['samples']}")


class SequenceCheck:
    """Rolling counter of ``bits`` bits: ``check(seq)`` -> (status, frames lost);
    status "rx_ok", "rx_duplicate" or "rx_reordered" (as ``tf_seq_check``).

    With a ``window`` W (the serial links, as the C node): with d = (seq -
    last) mod 2^bits, 1 <= d <= W is taken (d - 1 lost), 0 and up to W - 1
    behind are duplicate / reordered, anything else is "rx_window" and dropped, so one
    forged far-ahead sequence cannot make every genuine frame look late;
    ``resync`` such frames in a row, each +1, move the reference to them (the
    sender's real position after a gap longer than W)."""

    def __init__(self, bits, window=None, resync=None):
        self.mask = (1 << bits) - 1
        self.window = window
        self.resync = resync
        self.last = None
        self.beyond = None          # (last sequence dropped beyond the window, run length)

    def check(self, seq):
        seq &= self.mask
        if self.last is None:
            self.last = seq
            return "rx_ok", 0
        d = (seq - self.last) & self.mask
        if d == 0:
            return "rx_duplicate", 0
        if self.window is not None and self.window < d <= self.mask + 1 - self.window:
            run = self.beyond[1] + 1 if self.beyond and seq == (self.beyond[0] + 1) & self.mask else 1
            self.beyond = (seq, run)
            if run < self.resync:
                return "rx_window", 0
            d = 1                   # resynchronised: taken, the gap is not counted lost
        elif d > (self.mask >> 1 if self.window is None else self.mask + 1 - self.window):
            return "rx_reordered", 0
        self.last, self.beyond = seq, None
        return "rx_ok", d - 1


@dataclass
class SerialFrame:
    version: int
    type: int
    seq: int
    payload: bytes


class SerialCodec:
    """Serial frames of a :class:`~codegen.c.frame_layer.FrameSpec`."""

    def __init__(self, spec):
        self.spec = spec
        self.types = dict(spec.serial_types)
        self.names = {v: k for k, v in self.types.items()}
        t = spec.auth_trailer           # secured requests (docs/frames.md, Authentication)
        self.sizes = {"sample": spec.sample_payload, "output": spec.output_payload,
                      "parameter": (spec.parameter_payload, spec.secured_parameter_payload),
                      "reset": (0, 1, t, t + 1), "stats_request": (0, 1, t, t + 1),
                      "stats": spec.stats_payload, "echo": None}

    def encode(self, type_name, seq, payload=b""):
        raw = struct.pack("<BBH", self.spec.serial_version, self.types[type_name], seq & 0xFFFF) + bytes(payload)
        raw += struct.pack("<H", Crc16CcittFalse.calc(raw))
        return cobs.encode(raw) + b"\x00"

    def decode(self, encoded):
        """One frame without its delimiter -> (status, SerialFrame or None)."""
        if len(encoded) > self.spec.max_encoded:
            return "rx_oversize", None
        try:
            raw = cobs.decode(bytes(encoded))
        except cobs.DecodeError:
            return "rx_framing", None
        if len(raw) < SERIAL_HEADER + SERIAL_CRC:
            return "rx_length", None
        if Crc16CcittFalse.calc(raw[:-2]) != struct.unpack("<H", raw[-2:])[0]:
            return "rx_crc", None
        version, code, seq = struct.unpack("<BBH", raw[:4])
        if version != self.spec.serial_version:
            return "rx_version", None
        name = self.names.get(code)
        if name is None:
            return "rx_unknown", None
        payload = raw[4:-2]
        want = self.sizes[name]
        if isinstance(want, tuple):
            bad = len(payload) not in want
        else:
            bad = want is not None and len(payload) != want
        if bad or len(payload) > self.spec.max_payload:
            return "rx_length", None
        return "rx_ok", SerialFrame(version, code, seq, payload)

    def auth_id(self, type_name):
        """The auth_id of a serial type: the specification's base + its code."""
        return self.spec.auth_serial_base + self.types[type_name]

    def secured(self, type_name, seq, data, auth, freshness=None):
        """A secured frame: ``data | freshness | MAC`` (``auth``: an
        :class:`~sim_harness.verify.transports.auth.Authenticator`; its next freshness
        unless ``freshness`` is given)."""
        return self.encode(type_name, seq, auth.secure(self.auth_id(type_name), data, freshness))

    def sample_payload(self, values):
        return np.asarray(values, dtype="<f4").tobytes()

    def output_values(self, payload):
        """(input sequence, residuals float32, status uint32) of an output payload."""
        nres = self.spec.n_axes * len(self.spec.residuals)
        seq = struct.unpack("<H", payload[:2])[0]
        res = np.frombuffer(payload, "<f4", nres, 2)
        status = np.frombuffer(payload, "<u4", self.spec.n_axes * len(self.spec.banks), 2 + 4 * nres)
        return seq, res, status

    def stats_values(self, payload):
        return FrameStats(dict(zip(STAT_NAMES, struct.unpack(f"<{len(STAT_NAMES)}I", payload))))


class SerialStream:
    """Bytes in, (status, frame) out at each 0x00 delimiter; an over-long
    frame is dropped whole (rx_oversize) without growing the buffer."""

    def __init__(self, codec):
        self.codec = codec
        self.buf = bytearray()
        self.overflow = False

    def feed(self, data):
        out = []
        for chunk_end, part in _split(data):
            if len(self.buf) + len(part) > self.codec.spec.max_encoded:
                self.overflow = True
            elif not self.overflow:
                self.buf += part
            if chunk_end:
                if self.overflow:
                    out.append(("rx_oversize", None))
                elif self.buf:
                    out.append(self.codec.decode(self.buf))
                self.buf, self.overflow = bytearray(), False
        return out


def _split(data):
    parts = bytes(data).split(b"\x00")
    for i, p in enumerate(parts):
        yield i < len(parts) - 1, p


class CanCodec:
    """CAN messages of the generated DBC (cantools), CRC-8/SAE-J1850 and counters."""

    def __init__(self, spec, dbc_text):
        self.spec = spec
        self.db = cantools.database.load_string(dbc_text, "dbc")
        self.by_id = {m.frame_id: m for m in spec.can_messages()}

    @staticmethod
    def crc(frame_id, data):
        return Crc8SaeJ1850.calc(struct.pack("<H", frame_id) + bytes(data[1:]))

    def _encode(self, frame_id, signals):
        msg = self.db.get_message_by_frame_id(frame_id)
        data = bytearray(msg.encode(dict(signals, crc=0), padding=False, strict=False))
        data[0] = self.crc(frame_id, data)
        return bytes(data)

    def word_frame(self, kind, fd, index, word, counter):
        """(id, data) of an 8-byte word message: ``index`` u16 and a raw 32-bit
        ``word`` (built by hand: any bit pattern travels). The stats messages;
        for parameter and control ones an unauthenticated frame (the node refuses it)."""
        fid = self.message_id(kind, 0, fd)
        data = bytearray(struct.pack("<BBHI", 0, counter & 0xF, index & 0xFFFF, word & 0xFFFFFFFF))
        data[0] = self.crc(fid, data)
        return fid, bytes(data)

    def secured_frames(self, kind, fd, index, word, counter, auth, freshness=None):
        """[(id, data)] of a secured parameter or control message: ``[index u16 |
        word u32 | freshness u32 | MAC]`` whole (CAN FD) or in 6-byte segments
        (classic, multiplexer = segment); ``counter(id)`` gives each frame's
        rolling counter, ``auth`` the MAC and the freshness (its next one)."""
        fid = self.message_id(kind, 0, fd)
        secured = auth.secure(fid, struct.pack("<HI", index & 0xFFFF, word & 0xFFFFFFFF), freshness)
        parts = [secured] if fd else [secured[k:k + 6] for k in range(0, len(secured), 6)]
        out = []
        for seg, part in enumerate(parts):
            data = bytearray([0, (counter(fid) & 0xF) | (seg << 4)]) + part
            data += bytes(self.by_id[fid].length - len(data))
            data[0] = self.crc(fid, data)
            out.append((fid, bytes(data)))
        return out

    def parameter_frames(self, fd, index, word, counter, auth, freshness=None):
        """A parameter message: register ``index``, a parameter-record word (docs/update.md)."""
        return self.secured_frames("parameter", fd, index, word, counter, auth, freshness)

    def control_frames(self, fd, command, counter, auth, freshness=None):
        """A control message: ``command`` a name of :data:`codegen.c.frame_layer.CAN_COMMANDS`."""
        return self.secured_frames("control", fd, CAN_COMMANDS[command], 0, counter, auth, freshness)

    def message_id(self, kind, axis, fd):
        return next(m.frame_id for m in self.by_id.values() if m.kind == kind and m.axis == axis and m.fd == fd)

    def encode_values(self, kind, axis, fd, sample, values, counter):
        """[(id, data)] of one axis's values (float32 or uint32 per the layout);
        ``counter(id)`` gives each frame's rolling counter."""
        fid = self.message_id(kind, axis, fd)
        layout = self.by_id[fid]
        vals = [float(np.float32(v)) if t == "float" else int(v) for (n, t), v in zip(layout.values, values)]
        base = {"sample": sample & 0xFFFF}
        if fd:
            sig = dict(base, counter=counter(fid), **{n: v for (n, _), v in zip(layout.values, vals)})
            return [(fid, self._encode(fid, sig))]
        return [(fid, self._encode(fid, dict(base, counter=counter(fid), mux=k, **{layout.values[k][0]: v})))
                for k, v in enumerate(vals)]

    def decode(self, frame_id, data):
        """-> (status, layout, signals dict or None)."""
        layout = self.by_id.get(frame_id)
        if layout is None:
            return "rx_unknown", None, None
        if len(data) != layout.length:
            return ("rx_oversize" if len(data) > layout.length else "rx_length"), layout, None
        if self.crc(frame_id, data) != data[0]:
            return "rx_crc", layout, None
        if layout.fd and data[1] >> 4:
            return "rx_unknown", layout, None
        try:
            sig = self.db.decode_message(frame_id, bytes(data), decode_choices=False)
        except Exception:           # cantools: a multiplexer value with no signals
            return "rx_unknown", layout, None
        return "rx_ok", layout, sig
