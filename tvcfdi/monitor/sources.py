"""Where the monitor's samples come from: each source is an iterator of
:class:`Sample` with frame counters in ``.stats`` (docs/monitor.md).

* :class:`SerialTelemetry` - a board in bench mode on a serial port: it
  sends, per FDI step, a sample frame (its readings) and an output frame
  naming that frame's sequence (docs/frames.md, "Bench telemetry"); the
  monitor only listens.
* :class:`CanTelemetry` - a CAN bus on which ``FDI_INPUT_*`` and
  ``FDI_OUTPUT_*`` messages travel (a harness driving a node, or a board):
  the monitor only listens and pairs them by sample number.
* :class:`Feed` - the monitor is the harness: it resets the target (secured
  frames: the key file) and sends it a twin run, paced at the bench's rate
  (or ``speed`` times it), over serial (a port, the host node on a pty, the
  emulated Cortex-M7) or CAN (:meth:`SerialTransport.stream` / :meth:`CanTransport.stream`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from codegen.c.frame_layer import render_dbc
from sim_harness.verify.transports.codec import CanCodec, FrameStats, SequenceCheck, SerialCodec, SerialStream


@dataclass
class Sample:
    time: float                 # s
    seq: int
    inputs: np.ndarray          # float32, every axis's raw readings
    residuals: np.ndarray       # float32
    status: np.ndarray          # uint32


class SerialTelemetry:
    """Bench telemetry on a serial port (pyserial URL or path)."""

    def __init__(self, spec, port, baudrate=None):
        import serial
        self.spec = spec
        self.codec = SerialCodec(spec)
        try:
            self.ser = serial.serial_for_url(port, baudrate=baudrate or spec.baudrate, timeout=0.05)
        except (serial.SerialException, ValueError) as exc:
            raise ValueError(f"--serial {port}: cannot open ({exc})") from None
        self.stats = FrameStats()
        self.stop = False

    def __iter__(self):
        stream = SerialStream(self.codec)
        check = SequenceCheck(16, self.spec.sequence_window, self.spec.resync_frames)
        readings = {}
        t0 = time.monotonic()
        base, last = 0, None
        while not self.stop:
            data = self.ser.read(max(1, self.ser.in_waiting))
            for st, f in stream.feed(data):
                if st == "rx_ok":
                    st, lost = check.check(f.seq)
                    self.stats.add("rx_lost", lost)
                self.stats.add(st)
                if st != "rx_ok":
                    continue
                name = self.codec.names[f.type]
                if name == "sample":
                    readings = {f.seq: np.frombuffer(f.payload, "<f4").copy()}
                elif name == "output":
                    seq, res, status = self.codec.output_values(f.payload)
                    x = readings.pop(seq, None)
                    if x is None:
                        self.stats.add("rx_incomplete")
                        continue
                    if last is not None and seq < last:
                        base += 1 << 16
                    last = seq
                    self.stats.add("samples")
                    yield Sample(time.monotonic() - t0, base + seq, x, res.copy(), status.copy())

    def close(self):
        self.stop = True
        self.ser.close()


class CanTelemetry:
    """FDI input and output messages on a python-can bus, paired by sample number."""

    def __init__(self, spec, channel, interface="socketcan", fd=True):
        import can
        self.spec = spec
        self.codec = CanCodec(spec, render_dbc(spec))
        try:
            self.bus = can.Bus(interface=interface, channel=channel, fd=fd, receive_own_messages=False)
        except (can.CanError, ImportError, OSError, ValueError) as exc:
            raise ValueError(f"--can {channel} ({interface}): cannot open the bus ({exc})") from None
        self.stats = FrameStats()
        self.stop = False

    def __iter__(self):
        s = self.spec
        ni, nres, nb = len(s.inputs), len(s.residuals), len(s.banks)
        per_sample = s.n_axes * len(s.output_values)
        inputs, outputs = {}, {}
        t0 = time.monotonic()
        base, last = 0, None
        while not self.stop:
            msg = self.bus.recv(0.05)
            if msg is None:
                continue
            st, layout, sig = self.codec.decode(msg.arbitration_id, msg.data)
            self.stats.add(st)
            if st != "rx_ok" or layout.kind not in ("input", "output"):
                continue
            k = sig["sample"]
            names = [layout.values[sig["mux"]]] if layout.mux else layout.values
            store = inputs if layout.kind == "input" else outputs
            entry = store.setdefault(k, {})
            for name, _ in names:
                entry[(layout.axis, [v for v, _ in layout.values].index(name))] = sig[name]
            if len(outputs.get(k, ())) < per_sample:
                continue
            got, out = inputs.pop(k, {}), outputs.pop(k)
            for old in [j for j in inputs if j != k]:       # a sample whose outputs never came
                inputs.pop(old)
                self.stats.add("rx_incomplete")
            x = np.array([got.get((a, j), np.nan) for a in range(s.n_axes) for j in range(ni)], np.float32)
            res = np.array([out[(a, j)] for a in range(s.n_axes) for j in range(nres)], np.float32)
            status = np.array([out[(a, nres + j)] for a in range(s.n_axes) for j in range(nb)], np.uint32)
            if last is not None and k < last:
                base += 1 << 16
            last = k
            self.stats.add("samples")
            yield Sample(time.monotonic() - t0, base + k, x, res, status)

    def close(self):
        self.stop = True
        self.bus.shutdown()


class Feed:
    """The monitor as the harness: ``transport`` a :class:`SerialTransport` or
    :class:`CanTransport` (opened by the caller), ``inputs`` (n, n_raw) SI,
    ``sample_time`` s, ``speed`` x real time (0: as fast as the link goes)."""

    def __init__(self, transport, inputs, sample_time, speed=1.0):
        self.transport = transport
        self.inputs = np.asarray(inputs, np.float32)
        self.sample_time = sample_time
        self.speed = speed
        self.stop = False

    @property
    def stats(self):
        return getattr(self.transport, "stats", FrameStats())

    def __iter__(self):
        pace = None
        if self.speed > 0:
            t0 = time.monotonic() + 0.1

            def pace(k):
                return t0 + k * self.sample_time / self.speed - time.monotonic()
        for k, res, status in self.transport.stream(self.inputs, pace=pace):
            if self.stop:
                return
            yield Sample(k * self.sample_time, k, self.inputs[k], np.asarray(res, np.float32).copy(),
                         np.asarray(status, np.uint32).copy())

    def close(self):
        self.stop = True
        self.transport.close()
