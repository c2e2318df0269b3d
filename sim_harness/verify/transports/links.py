"""The three transports. Each ``run(inputs)`` drives the FDI sample by sample
with ``inputs`` (n, n_raw) SI readings (cast to float32) and returns a
:class:`TransportRun`: the residuals and status words that came back (NaN /
0 where a sample's outputs never arrived, ``received`` False) and the frame
statistics of the harness and, where it can report them, of the device.
"""
from __future__ import annotations

import os
import shutil
import re
import select
import struct
import subprocess
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass

import numpy as np

from codegen.c.build import build_host
from codegen.c.frame_layer import render_dbc
from codegen.config.frames import CAN_ANSWER_INDEX, STAT_NAMES
from codegen.c.update import RECORD_WORDS, RESULTS, check_revision, record_words
from sim_harness.verify.device import DeviceError, FirmwareLibrary
from sim_harness.verify.transports import node_build
from sim_harness.verify.transports.auth import Authenticator, check_freshness, load_key
from sim_harness.verify.transports.codec import CanCodec, FrameStats, SequenceCheck, SerialCodec, SerialStream
from sim_harness.verify.transports.node import NodeLibrary


class TransportError(RuntimeError):
    """The link or the device failed (no reply, a process died)."""


def run_secured_frames(lanes=1, records=0):
    """Secured frames (message counters) one ``run`` sends: the reset, a
    parameter record's every word, the stats request after it (one more per
    lane when there are several). The resynchronisation before the first
    reset takes none: it starts a new epoch."""
    return 2 + (lanes if lanes > 1 else 0) + RECORD_WORDS * records


def _nonce():
    return struct.unpack("<I", os.urandom(4))[0]


@dataclass
class TransportRun:
    transport: str
    target: str
    residuals: np.ndarray
    status: np.ndarray
    received: np.ndarray
    harness: FrameStats
    device: FrameStats | None
    wall_s: float
    lanes: list | None = None           # serial: the harness's counters per lane
    device_lanes: list | None = None    # serial: the device's counters per lane


def _empty(spec, n):
    nres, nst = spec.n_axes * len(spec.residuals), spec.n_axes * len(spec.banks)
    return (np.full((n, nres), np.nan, np.float32), np.zeros((n, nst), np.uint32), np.zeros(n, bool))


class DirectTransport:
    """ctypes calls into the generated FDI's host library (sim_harness.verify.device)."""

    name, target = "direct", "host"

    def __init__(self, spec, design, fdi_dir=node_build.FDI_DIR):
        self.spec = spec
        self._dir = tempfile.mkdtemp(prefix="tvcfdi-direct-")
        try:
            self.lib = FirmwareLibrary(build_host(fdi_dir, node_build.FDI_PREFIX, self._dir), design,
                                       node_build.FDI_PREFIX)
        except DeviceError as exc:
            self.close()
            if "digest" not in str(exc):
                raise
            raise ValueError(f"the configuration's FDI design is not the one generated in {fdi_dir} "
                             "(a changed parameter, threshold or filter): run `generate-firmware --config "
                             "<the same file>` to regenerate it, then verify") from None
        except BaseException:
            self.close()
            raise

    def run(self, inputs):
        t0 = time.perf_counter()
        out = self.lib.run(inputs, signals=False)
        n = out.residuals.shape[0]
        return TransportRun("direct", "host", out.residuals, out.status, np.ones(n, bool),
                            FrameStats({"samples": n}), None, time.perf_counter() - t0)

    def close(self):
        """Remove the build directory (the library stays mapped while loaded)."""
        shutil.rmtree(self._dir, ignore_errors=True)


class _CanDevice(threading.Thread):
    """The node library on its own python-can bus: the device side of a virtual bus."""

    def __init__(self, spec, model, bus_kwargs, key_file=None, store=None):
        import can
        super().__init__(daemon=True)
        self.node = NodeLibrary(spec, model, key_file=key_file, store=store)
        self.bus = can.Bus(**bus_kwargs)
        self.stop = threading.Event()

    def run(self):
        import can
        while not self.stop.is_set():
            msg = self.bus.recv(0.05)
            if msg is None:
                continue
            for fid, data in self.node.can_frame(msg.arbitration_id, msg.data):
                self.bus.send(can.Message(arbitration_id=fid, data=data, is_fd=len(data) > 8 or msg.is_fd,
                                          is_extended_id=False, bitrate_switch=msg.is_fd))


class CanTransport:
    """python-can: ``interface``/``channel`` (default a private ``virtual``
    bus with the node library as the device in a thread); ``fd`` True for CAN
    FD frames, False for classic multiplexed ones. ``key_file``: the
    authentication key (default ``$TVCFDI_KEY_FILE``); ``freshness``: the first
    message counter to send: the first reset resynchronises the device to it
    (a new epoch, docs/frames.md, Resynchronisation), whatever the device took
    before; refused (ValueError) when it leaves no room for a run.
    ``store``: the local device's persistence file (default none)."""

    name = "can"

    def __init__(self, spec, interface="virtual", channel=None, fd=True, model="fdi", local_device=None,
                 timeout=1.0, key_file=None, freshness=1, store=None, **bus_options):
        import can
        self.spec, self.fd, self.timeout = spec, fd, timeout
        check_freshness(freshness, run_secured_frames())
        self.auth = Authenticator(load_key(key_file), spec.mac_bytes, freshness)
        self.synced = False
        self.codec = CanCodec(spec, render_dbc(spec))
        channel = channel or f"tvcfdi-{uuid.uuid4().hex[:8]}"
        kwargs = dict(interface=interface, channel=channel, fd=fd, **bus_options)
        try:
            self.bus = can.Bus(receive_own_messages=False, **kwargs)
        except (can.CanError, ImportError, OSError, ValueError) as exc:
            raise ValueError(f"--can-interface {interface!r}: cannot open the bus on channel {channel!r} "
                             f"({exc})") from None
        local = (interface == "virtual") if local_device is None else local_device
        self.device = _CanDevice(spec, model, kwargs, key_file, store) if local else None
        self.target = "host" if local else f"{interface}:{channel}"
        if self.device:
            self.device.start()
        self.counters = {}

    def _counter(self, fid):
        c = self.counters.get(fid, 0)
        self.counters[fid] = (c + 1) & 0xF
        return c

    def send(self, fid, data):
        import can
        self.bus.send(can.Message(arbitration_id=fid, data=data, is_fd=self.fd, bitrate_switch=self.fd,
                                  is_extended_id=False))

    def _stats_words(self, frames, want):
        """Send ``frames``; {stat_index: value} of the stats messages that come
        back, until ``want`` (a set of indices) are there or the timeout."""
        for fid, data in frames:
            self.send(fid, data)
        got = {}
        deadline = time.perf_counter() + self.timeout
        while not want <= set(got) and time.perf_counter() < deadline:
            msg = self.bus.recv(max(0.0, deadline - time.perf_counter()))
            if msg is None:
                break
            st, layout, sig = self.codec.decode(msg.arbitration_id, msg.data)
            if st == "rx_ok" and layout.kind == "stats" and sig["stat_index"] in want:
                got[sig["stat_index"]] = int(sig["value"])
        return got

    def control(self, command):
        """Send a control command (reset, stats_request); the device's counters
        from its stats messages, a :class:`FrameStats`."""
        got = self._stats_words(self.codec.control_frames(self.fd, command, self._counter, self.auth),
                                set(range(len(STAT_NAMES))))
        if len(got) < len(STAT_NAMES):
            raise TransportError(f"{command}: {len(got)} of {len(STAT_NAMES)} stats messages from "
                                 f"{self.target} within {self.timeout} s")
        return FrameStats({STAT_NAMES[k]: v for k, v in got.items()})

    def _answer(self, frames, nonce):
        words = self._stats_words(frames, set(range(CAN_ANSWER_INDEX, CAN_ANSWER_INDEX + self.spec.answer_payload // 4)))
        try:
            return self.codec.answer(self.fd, self.auth, words, nonce)
        except ValueError as exc:
            raise TransportError(f"resynchronisation with {self.target}: {exc}") from None

    def synchronise(self):
        """Challenge, then sync (docs/frames.md, Resynchronisation): the device
        starts its next epoch with its last counter = ``auth.freshness - 1``."""
        nonce = _nonce()
        first = self._answer(self.codec.challenge_frames(self.fd, nonce, self._counter), nonce)
        last = self.auth.freshness - 1
        done = self._answer(self.codec.sync_frames(self.fd, self.auth, first.epoch, last, self._counter), nonce)
        if (done.epoch, done.last) != (first.epoch + 1, last) or not done.synced:
            raise TransportError(f"{self.target} did not take the resynchronisation: {done}")
        self.auth.epoch, self.synced = done.epoch, True
        return done

    def reset(self):
        """The device's FDI, counters and sequence checks start again (control
        message, answered by its counters); resynchronised first, once per transport."""
        if not self.synced:
            self.synchronise()
        return self.control("reset")

    def device_stats(self):
        return self.control("stats_request")

    def run(self, inputs):
        x = np.asarray(inputs, np.float32)
        res, status, got = _empty(self.spec, x.shape[0])
        t0 = time.perf_counter()
        for k, r, w in self.stream(x):
            res[k], status[k], got[k] = r, w, True
        wall = time.perf_counter() - t0
        return TransportRun("can", self.target, res, status, got, self.stats, self.device_stats(), wall)

    def stream(self, inputs, pace=None):
        """:meth:`run` as a generator: resets the device, then per sample sends
        its input messages and yields ``(k, residuals, status)`` once every
        output value of it came back (else it is not yielded). ``pace(k)``:
        seconds until sample k may be sent (None: at once). Counters in ``self.stats``."""
        s = self.spec
        x = np.asarray(inputs, np.float32)
        n, ni, nres, nb = x.shape[0], len(s.inputs), len(s.residuals), len(s.banks)
        stats = self.stats = FrameStats()
        seqs = {}
        check_freshness(self.auth.freshness, run_secured_frames())
        self.reset()
        per_sample = s.n_axes * len(s.output_values)
        for k in range(n):
            if pace is not None:
                time.sleep(max(0.0, pace(k)))
            res = np.full(s.n_axes * nres, np.nan, np.float32)
            status = np.zeros(s.n_axes * nb, np.uint32)
            for a in range(s.n_axes):
                for fid, data in self.codec.encode_values("input", a, self.fd, k, x[k, a * ni:(a + 1) * ni],
                                                          self._counter):
                    self.send(fid, data)
                    stats.add("tx_frames")
            have = set()
            deadline = time.perf_counter() + self.timeout
            while len(have) < per_sample and time.perf_counter() < deadline:
                msg = self.bus.recv(max(0.0, deadline - time.perf_counter()))
                if msg is None:
                    break
                st, layout, sig = self.codec.decode(msg.arbitration_id, msg.data)
                if st == "rx_ok" and layout.kind != "output":
                    st = "rx_unknown"
                if st == "rx_ok":
                    st, lost = seqs.setdefault(layout.frame_id, SequenceCheck(4)).check(sig["counter"])
                    stats.add("rx_lost", lost)
                stats.add(st)
                if st != "rx_ok":
                    continue
                if sig["sample"] != (k & 0xFFFF):
                    stats.add("rx_incomplete")
                    continue
                a = layout.axis
                names = [layout.values[sig["mux"]]] if layout.mux else layout.values
                for name, _ in names:
                    j = [v for v, _ in layout.values].index(name)
                    if j < nres:
                        res[a * nres + j] = np.float32(sig[name])
                    else:
                        status[a * nb + j - nres] = int(sig[name])
                    have.add((a, j))
            if len(have) == per_sample:
                stats.add("samples")
                yield k, res, status

    def close(self):
        if self.device:
            self.device.stop.set()
            self.device.join(2.0)
            self.device.bus.shutdown()
        self.bus.shutdown()


class SerialTransport:
    """pyserial. ``target`` "host": the node's tty program on pseudo-terminal
    pairs (its own process); "m7": the Cortex-M7 firmware under
    ``qemu-system-arm -M mps2-an500`` on QEMU ptys; or ``port``: a real port
    (``/dev/ttyACM0``) or any pyserial URL, the device already running (a
    list of them for several lanes).

    ``lanes``: parallel links (docs/frames.md, Lanes): frame sequence s goes
    out on lane s mod lanes, the device takes frames in sequence order and
    answers on the lane a frame came on. Default 1 (a real port, the host
    tty program); the emulated M7 defaults to the spec's ``max_lanes``
    (UART0..3), since QEMU moves one byte per UART per main-loop iteration.
    ``window``: sample frames in flight before waiting for outputs (at least
    2 lanes + 1, so that a frame lost on one lane cannot stall the others).
    ``key_file``, ``freshness``: as :class:`CanTransport`; ``revision``: the
    first parameter-record revision to send (each record takes the next);
    ``store``: the host tty program's persistence file (``--store``, default none)."""

    name = "serial"

    def __init__(self, spec, target="host", port=None, model="fdi", window=16, timeout=5.0, baudrate=None,
                 lanes=None, key_file=None, freshness=1, revision=1, store=None):
        import serial
        ports = [port] if isinstance(port, str) else list(port or [])
        if lanes is None:
            lanes = len(ports) if ports else (spec.max_lanes if target == "m7" else 1)
        if lanes not in (1, 2, 4, 8) or lanes > spec.max_lanes:
            raise ValueError(f"lanes {lanes}: 1, 2, 4 or 8, at most max_lanes = {spec.max_lanes}")
        if ports and len(ports) != lanes:
            raise ValueError(f"{len(ports)} ports for {lanes} lanes")
        self.spec, self.lanes, self.timeout = spec, lanes, timeout
        check_freshness(freshness, run_secured_frames(lanes))
        self.auth = Authenticator(load_key(key_file), spec.mac_bytes, freshness)
        self.synced = False
        self.revision = check_revision(revision)
        self.window = max(window, 2 * lanes + 1)
        self.codec = SerialCodec(spec)
        self.proc = None
        self._slaves = []
        self.target = target if not ports else ",".join(ports)
        if not ports and target == "host":
            masters = []
            for _ in range(lanes):
                master, slave = os.openpty()
                masters.append(master)
                self._slaves.append(slave)
            program = node_build.tty_program(model, key_file=key_file)
            opts = ["--store", str(store)] if store is not None else []
            self.proc = subprocess.Popen([str(program), *opts, *map(str, masters)], pass_fds=masters)
            for m in masters:
                os.close(m)
            ports = [os.ttyname(s) for s in self._slaves]
        elif store is not None:
            raise ValueError("store: the host tty program's file; a port or the M7 keeps its own")
        elif not ports and target == "m7":
            ports = self._start_qemu(node_build.m7_elf(model, key_file=key_file), lanes)
        elif not ports:
            raise ValueError(f"target {target!r}: host or m7 (or give a port)")
        self.sers = [serial.serial_for_url(p, baudrate=baudrate or spec.baudrate, timeout=0.05) for p in ports]
        self.ser = self.sers[0]
        self.tx_seq = 0

    def _start_qemu(self, elf, lanes):
        self.proc = subprocess.Popen(["qemu-system-arm", "-M", "mps2-an500", "-display", "none", "-monitor",
                                      "none", *["-serial", "pty"] * lanes, "-kernel", str(elf)],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        ports = []
        for _ in range(lanes):
            line = self.proc.stdout.readline()
            m = re.search(r"(/dev/pts/\d+)", line)
            if not m:
                self.proc.kill()
                raise TransportError(f"qemu-system-arm did not open a pty: {line.strip()!r}")
            ports.append(m.group(1))
        return ports

    def write(self, type_name, payload=b""):
        """One frame with the next sequence, on its lane (sequence mod lanes); the lane."""
        lane = self.tx_seq % self.lanes
        self.sers[lane].write(self.codec.encode(type_name, self.tx_seq, payload))
        self.tx_seq = (self.tx_seq + 1) & 0xFFFF
        return lane

    def write_secured(self, type_name, data=b""):
        """A secured frame (``data | freshness | MAC``, the next freshness); the lane."""
        return self.write(type_name, self.auth.secure(self.codec.auth_id(type_name), data))

    def record(self, axis, values):
        """The words of a parameter record for ``axis`` with the next revision."""
        words = record_words(axis, values, revision=self.revision)
        self.revision += 1
        return words

    def _read(self):
        """[(lane, bytes)] that arrived (waits up to the port timeout for the first)."""
        if self.lanes == 1:
            return [(0, self.ser.read(max(1, self.ser.in_waiting)))]
        ready, _, _ = select.select([s.fileno() for s in self.sers], [], [], 0.05)
        return [(k, s.read(max(1, s.in_waiting))) for k, s in enumerate(self.sers) if s.fileno() in ready]

    def _await(self, lane, type_name):
        streams = [SerialStream(self.codec) for _ in self.sers]
        deadline = time.perf_counter() + self.timeout
        while time.perf_counter() < deadline:
            for k, data in self._read():
                for st, f in streams[k].feed(data):
                    if k == lane and st == "rx_ok" and self.codec.names[f.type] == type_name:
                        return f
        raise TransportError(f"no {type_name} frame from {self.target} lane {lane} within {self.timeout} s")

    def _answer(self, frame, nonce):
        self.sers[0].write(frame)
        try:
            return self.codec.answer(self.auth, self._await(0, "challenge").payload, nonce)
        except ValueError as exc:
            raise TransportError(f"resynchronisation with {self.target}: {exc}") from None

    def synchronise(self):
        """Challenge, then sync, on lane 0 (docs/frames.md, Resynchronisation):
        the device starts its next epoch with its last counter = ``auth.freshness - 1``."""
        nonce = _nonce()
        first = self._answer(self.codec.challenge(nonce), nonce)
        last = self.auth.freshness - 1
        done = self._answer(self.codec.sync(self.auth, first.epoch, last), nonce)
        if (done.epoch, done.last) != (first.epoch + 1, last) or not done.synced:
            raise TransportError(f"{self.target} did not take the resynchronisation: {done}")
        self.auth.epoch, self.synced = done.epoch, True
        return done

    def reset(self):
        """RESET frame (sequence 0, lane 0; payload the lane count when lanes > 1):
        the device re-initialises FDI, counters and lanes; resynchronised first,
        once per transport."""
        self.tx_seq = 0
        for s in self.sers:
            s.reset_input_buffer()
        if not self.synced:
            self.synchronise()
        lane = self.write_secured("reset", bytes([self.lanes]) if self.lanes > 1 else b"")
        return self._await(lane, "stats")

    def register(self, index, word=0, reply=True):
        """One parameter frame (register ``index``, 32-bit ``word``); the device's
        reply word, or None when ``reply`` is False (record writes have none)."""
        lane = self.write_secured("parameter", struct.pack("<HI", index, word))
        if not reply:
            return None
        f = self._await(lane, "parameter")
        return struct.unpack("<HI", f.payload)[1]

    def update_parameters(self, axis, values):
        """Send a parameter record for ``axis`` (docs/update.md); the result name."""
        words = self.record(axis, values)
        for i, w in enumerate(words[:-1]):
            self.register(i, w, reply=False)
        return RESULTS[self.register(len(words) - 1, words[-1])]

    def device_stats(self, lane=None):
        """The device's counters: every lane summed, or those of ``lane``."""
        at = self.write_secured("stats_request", b"" if lane is None else bytes([lane]))
        f = self._await(at, "stats")
        return self.codec.stats_values(f.payload)

    def _flush_round(self):
        """One echo frame on every lane: a lane whose frame was lost gets a later
        one, so the device's in-order merge goes on (it counts the loss)."""
        for _ in range(self.lanes):
            self.write("echo")

    def run(self, inputs, updates=None, reset=True):
        """``updates``: {sample index: [(axis, parameter values)]}, parameter
        records sent just before that sample (checked by the device, then in
        force, docs/update.md); their results are in ``self.update_results``
        [(sample, result)]. ``reset`` False: go on from the device's state (no
        reset frame; the frame counters then include what came before).
        ``self.lane_stats``: the harness's counters per lane (the run's
        ``harness`` sums them); the run's ``device_lanes``: the device's."""
        x = np.asarray(inputs, np.float32)
        res, status, got = _empty(self.spec, x.shape[0])
        t0 = time.perf_counter()
        for k, r, w in self.stream(x, updates, reset=reset):
            res[k], status[k], got[k] = r, w, True
        wall = time.perf_counter() - t0
        device = self.device_stats()
        lanes = [self.device_stats(k) for k in range(self.lanes)] if self.lanes > 1 else [device]
        return TransportRun("serial", self.target, res, status, got, self.stats, device, wall, self.lane_stats, lanes)

    def stream(self, inputs, updates=None, pace=None, reset=True):
        """:meth:`run` as a generator: resets the device (unless not ``reset``), then yields ``(k,
        residuals, status)`` as sample k's outputs come back (a sample whose
        outputs never come is counted lost, not yielded). ``pace(k)``: seconds
        until sample k may be sent (<= 0: now; None: as fast as the window
        allows), for a live run at the bench's rate. Counters in
        ``self.stats`` and ``self.lane_stats``."""
        x = np.asarray(inputs, np.float32)
        n = x.shape[0]
        stats = self.stats = FrameStats()
        lane_stats = self.lane_stats = [FrameStats() for _ in self.sers]

        def add(lane, name, k=1):
            stats.add(name, k)
            lane_stats[lane].add(name, k)

        updates = updates or {}
        n_records = sum(map(len, updates.values()))
        check_freshness(self.auth.freshness, run_secured_frames(self.lanes, n_records))
        check_revision(self.revision + max(n_records - 1, 0))          # refused before anything is sent
        for recs in updates.values():
            for axis, values in recs:
                record_words(axis, values, revision=self.revision)
        if reset:
            self.reset()
        self.update_results, commits = [], {}
        streams = [SerialStream(self.codec) for _ in self.sers]
        seqs = [SequenceCheck(16, self.codec.spec.sequence_window, self.codec.spec.resync_frames)
                for _ in self.sers]
        pending = {}
        sent = done = 0
        last_progress = time.perf_counter()
        while done < n:
            while sent < n and len(pending) < self.window and (pace is None or pace(sent) <= 0):
                for axis, values in updates.get(sent, ()):
                    for i, w in enumerate(self.record(axis, values)):
                        self.register(i, w, reply=False)
                    commits[len(commits)] = sent
                pending[self.tx_seq] = sent
                add(self.write("sample", self.codec.sample_payload(x[sent])), "tx_frames")
                sent += 1
            if not pending:                 # paced: nothing in flight until the next sample is due
                time.sleep(min(0.01, max(0.0, pace(sent))) if pace is not None and sent < n else 0.0)
                last_progress = time.perf_counter()
                continue
            chunks = self._read()
            now = time.perf_counter()
            if any(data for _, data in chunks):
                last_progress = now
            elif now - last_progress > self.timeout:
                for k in pending:
                    add(k % self.lanes, "rx_lost")
                pending.clear()
                done = sent
                last_progress = now
                if self.lanes > 1:
                    self._flush_round()
                continue
            for lane, data in chunks:
                for st, f in streams[lane].feed(data):
                    name = self.codec.names[f.type] if st == "rx_ok" else None
                    if name in ("parameter", "echo"):
                        seqs[lane].check(f.seq)
                        if name == "parameter":
                            self.update_results.append((commits[len(self.update_results)],
                                                        RESULTS[struct.unpack("<HI", f.payload)[1]]))
                        continue
                    if st == "rx_ok" and name != "output":
                        st = "rx_unknown"
                    if st == "rx_ok":
                        st, lost = seqs[lane].check(f.seq)
                        add(lane, "rx_lost", lost)
                    add(lane, st)
                    if st != "rx_ok":
                        continue
                    in_seq, r, w = self.codec.output_values(f.payload)
                    k = pending.pop(in_seq, None)
                    if k is None:
                        add(lane, "rx_incomplete")
                        continue
                    add(lane, "samples")
                    done = sent - len(pending)
                    yield k, r, w
            if self.proc is not None and self.proc.poll() is not None:
                raise TransportError(f"the device process exited with {self.proc.returncode}")

    def close(self):
        try:
            for s in self.sers:
                s.close()
        finally:
            if self.proc is not None:
                self.proc.kill()
                self.proc.wait(5)
                if self.proc.stdout:
                    self.proc.stdout.close()
            for fd in self._slaves:
                os.close(fd)
            self._slaves = []


def open_transport(name, spec, design=None, target="host", **options):
    """A transport by name: direct, can, serial (``options`` go to its class)."""
    if name == "direct":
        if target != "host":
            raise ValueError("the direct transport calls the host library: --target host")
        return DirectTransport(spec, design)
    if name == "can":
        if target != "host":
            raise ValueError("the emulated Cortex-M7 talks serial frames: use --transport serial")
        return CanTransport(spec, **options)
    if name == "serial":
        return SerialTransport(spec, target=target, **options)
    raise ValueError(f"transport {name!r}: direct, can or serial")
