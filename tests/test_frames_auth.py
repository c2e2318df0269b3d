"""Authenticated frames (issue 15 items 2-3, docs/frames.md Authentication):
the C MAC equals the ``cryptography`` HMAC-SHA-256/64, resets, stats requests
and parameter records are taken only when authentic and fresh, and the
bus attacks of the issue (reset spam, a forged record, a replayed record)
leave a 3 A i_meas_1 fault isolated while each attack is counted."""
from __future__ import annotations

import ctypes
import math
import os
import struct
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from codegen.apps.fly_safe import fly_safe_design
from codegen.c import update
from codegen.c.frame_layer import render_dbc
from codegen.config.fdi import parse_fdi
from codegen.config.frames import STAT_NAMES, parse_frames
from codegen.config import ConfigError, load_config
from codegen.discrete.evaluation import ISOLATED, status_field
from sim_harness.verify.reference import run_float32
from sim_harness.verify.transports.auth import (Authenticator, KeyFileError, key_file, key_header, load_key,
                                                new_key_file)
from sim_harness.verify.transports.codec import CanCodec, SerialCodec, SerialStream
from sim_harness.verify.transports.links import SerialTransport
from sim_harness.verify.transports.node import NodeLibrary
from test_transport_cases import SECTION_6_3, sine_with_faults

SPEC = load_config().frames
CODEC = SerialCodec(SPEC)
CAN = CanCodec(SPEC, render_dbc(SPEC))
KEY = load_key()


def auth():
    return Authenticator(KEY, SPEC.mac_bytes)


@pytest.fixture(scope="module")
def node():
    return NodeLibrary(SPEC, "fdi")


def _lib(node):
    lib = node.lib
    lib.tf_auth_init.argtypes = [ctypes.c_void_p]
    lib.tf_auth_mac.argtypes = [ctypes.c_void_p, ctypes.c_uint16, ctypes.c_uint32, ctypes.c_uint32,
                                ctypes.c_char_p, ctypes.c_uint32, ctypes.c_void_p]
    lib.tf_ct_equal.restype = ctypes.c_uint32
    lib.tf_ct_equal.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_uint32]
    return lib


def test_c_mac_is_the_cryptography_hmac_sha256_truncated(node):
    """Every data length 0..64 (one and two SHA-256 blocks, the 55/56-byte padding edge)."""
    lib = _lib(node)
    state = ctypes.create_string_buffer(256)
    lib.tf_auth_init(state)
    rng = np.random.default_rng(4)
    a = auth()
    for n in range(65):
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        aid, fresh, epoch = int(rng.integers(0, 1 << 16)), int(rng.integers(0, 1 << 32)), int(rng.integers(0, 1 << 32))
        mac = ctypes.create_string_buffer(SPEC.mac_bytes)
        lib.tf_auth_mac(state, aid, epoch, fresh, data, n, mac)
        assert mac.raw == a.mac(aid, fresh, data, epoch=epoch), n
    # a different key gives a different MAC (the build's key is the one used)
    assert Authenticator(bytes(32), 8).mac(1, 1, b"") != a.mac(1, 1, b"")
    assert a.mac(1, 1, b"", epoch=1) != a.mac(1, 1, b"", epoch=2)      # the epoch is covered


def test_constant_time_compare(node):
    lib = _lib(node)
    x = bytes(range(8))
    assert lib.tf_ct_equal(x, x, 8) == 1 and lib.tf_ct_equal(x, x, 0) == 1
    for i in range(8):
        for bit in range(8):
            y = bytearray(x)
            y[i] ^= 1 << bit
            assert lib.tf_ct_equal(x, bytes(y), 8) == 0


def test_key_files(tmp_path):
    k = new_key_file(tmp_path / "k")
    assert oct(os.stat(k).st_mode & 0o777) == "0o600" and len(load_key(k)) == 32
    with pytest.raises(FileExistsError):
        new_key_file(k)
    (tmp_path / "short").write_text("abcd")
    with pytest.raises(KeyFileError, match=r"short: 2 bytes; a key has 16\.\.64"):
        load_key(tmp_path / "short")
    (tmp_path / "nothex").write_text("zz" * 16)
    with pytest.raises(KeyFileError, match="nothex: not hex text"):
        load_key(tmp_path / "nothex")
    with pytest.raises(KeyFileError, match="no such file|No such file"):
        load_key(tmp_path / "missing")
    assert "TF_KEY_INIT" in key_header(load_key(k)) and f"0x{load_key(k)[0]:02X}u" in key_header(load_key(k))
    proc = subprocess.run([sys.executable, "-m", "sim_harness.verify.transports.auth", "header", str(tmp_path / "nothex"),
                           str(tmp_path / "h.h")], capture_output=True, text=True)
    assert proc.returncode == 2 and "not hex text" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "h.h").exists()


def test_no_key_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("TVCFDI_KEY_FILE")
    with pytest.raises(KeyFileError, match="no key file: set TVCFDI_KEY_FILE"):
        key_file()


def _stats(reply):
    (st, f), = SerialStream(CODEC).feed(reply)
    assert st == "rx_ok" and CODEC.names[f.type] == "stats"
    return CODEC.stats_values(f.payload)


def test_serial_reset_only_when_authentic_and_fresh(node):
    node.reset()
    a = auth()
    node.synchronise(a)
    assert _stats(node.serial_bytes(CODEC.secured("reset", 0, b"", a)))["rx_ok"] == 1
    x = np.ones(12, np.float32)
    assert node.serial_bytes(CODEC.encode("sample", 1, CODEC.sample_payload(x)))
    good = CODEC.secured("reset", 2, b"", a)                 # taken: counters start again
    replay = good
    forged = bytearray(a.secure(CODEC.auth_id("reset"), b""))
    forged[-1] ^= 1
    assert _stats(node.serial_bytes(good))["samples"] == 0
    assert node.serial_bytes(CODEC.encode("sample", 3, CODEC.sample_payload(x)))
    assert node.serial_bytes(replay) == b""                  # the same frame again: stale
    assert node.serial_bytes(CODEC.encode("reset", 3, b"")) == b""           # no MAC at all
    assert node.serial_bytes(CODEC.encode("reset", 4, bytes(forged))) == b""  # a wrong MAC
    other = Authenticator(bytes(range(32)), SPEC.mac_bytes, freshness=10 ** 6)
    assert node.serial_bytes(CODEC.secured("reset", 5, b"", other)) == b""   # another key
    s = node.stats()
    assert s["samples"] == 1 and s["rx_stale"] == 1 and s["rx_auth"] == 3
    # a stats request and a parameter frame are secured the same way
    assert node.serial_bytes(CODEC.encode("stats_request", 6, b"")) == b""
    assert node.serial_bytes(CODEC.encode("parameter", 7, struct.pack("<HI", 0x4000, 0))) == b""
    assert _stats(node.serial_bytes(CODEC.secured("stats_request", 8, b"", a)))["rx_auth"] == 5


def test_freshness_survives_a_reset(node):
    """Frames taken before an authentic reset cannot be replayed after it."""
    node.reset()
    a = auth()
    node.synchronise(a)
    first = a.secure(CODEC.auth_id("stats_request"), b"")
    assert node.serial_bytes(CODEC.encode("stats_request", 0, first))
    assert node.serial_bytes(CODEC.secured("reset", 1, b"", a))
    assert node.serial_bytes(CODEC.encode("stats_request", 2, first)) == b""   # re-sequenced: in order
    assert _stats(node.serial_bytes(CODEC.secured("stats_request", 3, b"", a)))["rx_stale"] == 1


def _counter():
    c = {}

    def next_counter(fid):
        c[fid] = (c.get(fid, -1) + 1) & 0xF
        return c[fid]
    return next_counter


def _recounted(fid, data, counter):
    """An attacker's copy of a frame with the rolling counter the bus expects next
    (the CRC-8 and counter are not secret; the MAC does not cover them)."""
    d = bytearray(data)
    d[1] = (d[1] & 0xF0) | (counter(fid) & 0xF)
    d[0] = CAN.crc(fid, d)
    return fid, bytes(d)


@pytest.mark.parametrize("fd", [True, False])
def test_can_reset_forged_replayed_unauthenticated(node, fd):
    node.reset()
    a, counter = auth(), _counter()
    node.synchronise(a)
    reset = CAN.control_frames(fd, "reset", counter, a)
    out = []
    for f in reset:
        out += node.can_frame(*f)
    assert len(out) == len(STAT_NAMES)
    for f in reset:                                         # replayed (counters made right): stale
        assert node.can_frame(*_recounted(*f, counter)) == []
    forged = CAN.control_frames(fd, "reset", counter, Authenticator(bytes(32), SPEC.mac_bytes, 99))
    for f in forged:
        assert node.can_frame(*f) == []
    s = node.stats()
    assert s["rx_stale"] == 1 and s["rx_auth"] == 1 and s["rx_ok"] == (1 if fd else 1 + 2 * 2)
    if fd:      # the old unauthenticated 8-byte layout is not a control message any more
        assert node.can_frame(*CAN.word_frame("control", True, 1, 0, 3)) == [] and node.stats()["rx_length"] == 1


def test_classic_segments_are_never_stitched_across_messages(node):
    """A stray unauthenticated segment 0 takes the rolling counter the genuine
    message's segment 0 then repeats: that one is dropped as a duplicate, and
    its segments 1, 2 continue the stray one in order. The stitched message is
    refused by its MAC (rx_auth), nothing is applied; the next genuine message,
    in sequence, is taken whole."""
    node.reset()
    a, counter = auth(), _counter()
    node.synchronise(a)
    for f in CAN.control_frames(True, "reset", counter, a):
        node.can_frame(*f)
    before = node.stats()
    genuine = CAN.parameter_frames(False, 0, 0x12345678, counter, a)     # counters c, c+1, c+2
    fid, seg0 = genuine[0]
    stray = bytearray(seg0)
    stray[2:8] = bytes([0x55] * 6)                                       # other data, same counter
    stray[0] = CAN.crc(fid, stray)
    node.can_frame(fid, bytes(stray))
    for f in genuine:
        assert node.can_frame(*f) == []
    s = node.stats()
    assert s["rx_duplicate"] - before["rx_duplicate"] == 1
    assert s["rx_auth"] - before["rx_auth"] == 1 and s["rx_stale"] == before["rx_stale"]
    s0 = s
    for f in CAN.parameter_frames(False, 0, 0x12345678, counter, a):
        node.can_frame(*f)
    s = node.stats()
    assert s["rx_auth"] == s0["rx_auth"] and s["rx_ok"] - s0["rx_ok"] == 3


# -- the bus attacks, while a 3 A i_meas_1 fault is injected -----------------------

def _only(signal):
    """The Section 6.3 scenario with only its fault on ``signal``."""
    head, *faults = SECTION_6_3.split("[[fault]]")
    return head + "[[fault]]" + next(f for f in faults if f'signal = "{signal}"' in f)


DURATION, ONSET = 3.5, 2000          # the 3 A i_meas_1 bias (pitch) starts at 2 s
# share of the samples from 0.3 s after the onset that read "isolated: i_meas_1": 0.945 with the
# default design (the quiet test reads "detected" while r1_PS nears its current-following threshold)
ISOLATED_SHARE = 0.9


def fault_inputs():
    return sine_with_faults(DURATION, scenario=_only("i_meas_1"))


def run_can(node, x, attacks=None, before=()):
    """Samples over CAN FD on a freshly reset node; ``attacks`` {sample: [frames
    or callables returning frames]} go on the bus before that sample's inputs.
    Returns (status (n, 4), residuals (n, 10), node stats)."""
    node.reset()
    counter, a = _counter(), auth()
    node.synchronise(a)
    for f in CAN.control_frames(True, "reset", counter, a):
        node.can_frame(*f)
    for make in before:
        for f in make(counter, a):
            node.can_frame(*f)
    status = np.zeros((len(x), 4), np.uint32)
    res = np.zeros((len(x), 10), np.float32)
    for k in range(len(x)):
        for make in (attacks or {}).get(k, ()):
            for f in make(counter, a):
                assert not [r for r in node.can_frame(*f) if CAN.by_id[r[0]].kind == "stats"], "attack answered"
        out = []
        for ax in range(SPEC.n_axes):
            for f in CAN.encode_values("input", ax, True, k, x[k, 6 * ax:6 * ax + 6], counter):
                out += node.can_frame(*f)
        assert len(out) == SPEC.n_axes
        for fid, data in out:
            ax = CAN.by_id[fid].axis
            vals = struct.unpack("<5f2I", data[4:32])
            res[k, 5 * ax:5 * ax + 5] = vals[:5]
            status[k, 2 * ax:2 * ax + 2] = vals[5:]
    return status, res, node.stats()


def _isolated_share(status):
    """Share of samples from 0.3 s after the onset with pitch power_stage isolated."""
    return float(np.mean(status_field(status[ONSET + 300:, 0], "state") == ISOLATED))


@pytest.fixture(scope="module")
def clean(node):
    status, res, stats = run_can(node, fault_inputs())
    assert _isolated_share(status) > ISOLATED_SHARE       # the fault is isolated without an attack
    return status, res, stats


def record_frames(axis, values, revision):
    """A parameter record for ``axis`` as CAN FD frames, made by ``make(counter, auth)``."""
    words = update.record_words(axis, values, revision=revision)
    return lambda counter, a: [f for i, w in enumerate(words) for f in CAN.parameter_frames(True, i, w, counter, a)]


def test_reset_spam_is_refused_and_counted(node, clean):
    """A forged and a replayed reset every 290 ms: the fault stays isolated, bit
    for bit as without them, and every attack frame is counted."""
    x = fault_inputs()
    captured = []
    forger = Authenticator(os.urandom(32), SPEC.mac_bytes, freshness=1 << 30)

    def capture(counter, a):        # the run's own reset (freshness 1 of its epoch), as a listener saw it
        captured[:] = CAN.control_frames(True, "reset", lambda fid: 0, Authenticator(KEY, SPEC.mac_bytes, 1, a.epoch))
        return []

    def forged(counter, a):
        return CAN.control_frames(True, "reset", counter, forger)

    def replayed(counter, a):
        return [_recounted(*f, counter) for f in captured]
    attacks = {k: [forged, replayed] for k in range(145, len(x), 290)}   # before and during the fault
    status, res, stats = run_can(node, x, attacks, before=[capture])
    assert np.array_equal(status, clean[0]) and res.tobytes() == clean[1].tobytes()
    assert _isolated_share(status) > ISOLATED_SHARE
    n = len(attacks)
    assert stats["rx_auth"] == n and stats["rx_stale"] == n
    assert stats["samples"] == len(x) and stats["rx_ok"] == clean[2]["rx_ok"]


def test_forged_record_is_refused_and_counted(node, clean):
    """L_g x 3 and L_g = L_a = 0 signed with a wrong key: refused frame by frame."""
    x, cfg = fault_inputs(), load_config()
    forger = Authenticator(os.urandom(32), SPEC.mac_bytes, freshness=1 << 30)
    nwords = 3 + 2 * 15
    bad = [dict(cfg.axes["pitch"], L_g=3 * cfg.axes["pitch"]["L_g"]),
           dict(cfg.axes["pitch"], L_g=0.0, L_a=0.0)]

    def forged(values):
        words = update.record_words(0, values, revision=1 << 20)
        return lambda counter, a: [f for i, w in enumerate(words)
                                   for f in CAN.parameter_frames(True, i, w, counter, forger)]
    status, res, stats = run_can(node, x, {ONSET + 200: [forged(bad[0])], ONSET + 500: [forged(bad[1])]})
    assert np.array_equal(status, clean[0]) and res.tobytes() == clean[1].tobytes()
    assert stats["rx_auth"] == 2 * nwords and stats["rx_stale"] == 0


def test_replayed_record_is_refused_and_counted(node, clean):
    """A genuine record (revision 1, the design values) applied at the start,
    then captured and replayed 0.2 s and 0.8 s into the fault: stale every frame."""
    x, cfg = fault_inputs(), load_config()
    nwords = 3 + 2 * 15
    genuine = record_frames(0, cfg.axes["pitch"], 1)
    captured = []

    def capture(counter, a):
        captured[:] = genuine(counter, a)
        return captured

    def replayed(counter, a):
        return [_recounted(*f, counter) for f in captured]
    status, res, stats = run_can(node, x, {ONSET + 200: [replayed], ONSET + 800: [replayed]}, before=[capture])
    # the design values again: the same coefficients, so the same outputs as the clean run
    assert np.array_equal(status, clean[0]) and res.tobytes() == clean[1].tobytes()
    assert stats["rx_stale"] == 2 * nwords and stats["rx_auth"] == 0
    assert _isolated_share(status) > ISOLATED_SHARE


def test_authentic_but_implausible_or_rolled_back_record_is_refused(node, clean):
    """Even with the key: L_g x 3 is implausible, an older revision a rollback;
    the device counts both (update counters over serial) and isolates on."""
    x, cfg = fault_inputs(), load_config()
    p = cfg.axes["pitch"]
    status, res, stats = run_can(node, x, {ONSET + 200: [record_frames(0, dict(p, L_g=3 * p["L_g"]), 5)],
                                           ONSET + 500: [record_frames(0, p, 4)],
                                           ONSET + 600: [record_frames(0, p, 3)]})
    a = auth()
    a.freshness = 1 << 31          # above every freshness run_can's harness used, in the node's epoch
    a.epoch = node.challenge(a).epoch
    seq = [0]

    def read(index):
        seq[0] += 1
        (_st, f), = SerialStream(CODEC).feed(node.serial_bytes(
            CODEC.secured("parameter", seq[0], struct.pack("<HI", index, 0), a)))
        return struct.unpack("<HI", f.payload)[1]
    counts = {n: read(0x4000 + k) for k, n in enumerate(update.RESULTS)}
    assert counts["implausible"] == 1 and counts["applied"] == 1 and counts["rollback"] == 1
    assert _isolated_share(status) > ISOLATED_SHARE and math.isfinite(float(res[-1, 0]))


def test_python_check_mirrors_the_node():
    a, b = auth(), auth()
    first, second = a.secure(7, b"ab"), a.secure(7, b"cd")
    assert b.check(7, second) == "rx_ok" and b.check(7, first) == "rx_stale" and b.check(7, second) == "rx_stale"
    assert b.check(8, a.secure(7, b"")) == "rx_auth"            # another auth_id
    assert b.check(7, b"short") == "rx_auth"
    with pytest.raises(ValueError, match="freshness 0"):
        a.secure(7, b"", freshness=0)


def test_bad_auth_and_limit_settings_name_the_key():
    cfg = load_config()
    raw = tomllib.loads(cfg.path.read_text())
    raw["frames"]["auth"]["mac"] = "CRC-32"
    with pytest.raises(ConfigError, match=r"\[frames\].auth.mac: 'CRC-32'; supported: HMAC-SHA-256/64"):
        parse_frames(raw)
    for bad, match in (({"L_q": 0.1}, r"update_limits: unknown key\(s\) \['L_q'\]"),
                       ({"relative": 0.0}, r"update_limits.relative: 0.0 must be a finite positive number"),
                       ({"L_g": "x"}, r"update_limits.L_g: 'x' is not a number")):
        with pytest.raises(ConfigError, match=match):
            parse_fdi({**cfg.raw["fdi"], "update_limits": bad}, "cfg [fdi]", cfg.sample_rate_hz)


def test_parameter_limits():
    lim = dict((n, (lo, hi)) for n, lo, hi in update.parameter_limits(
        [("L_g", 0.1), ("eta", 0.9), ("b_a", 0.0), ("k_s", 1e6)], {"k_s": 2.0}))
    assert lim["L_g"] == (0.1 - 0.05, 0.1 + 0.05) and lim["eta"] == (0.45, 1.0)
    assert lim["b_a"] == (0.0, 0.0) and lim["k_s"][0] == math.ulp(0.0) and lim["k_s"][1] == 3e6
    assert update.plausible(update.parameter_limits([("L_g", 0.1)]), {"L_g": 0.3}) == ["L_g"]
    assert update.plausible(update.parameter_limits([("L_g", 0.1)]), {"L_g": math.nan}) == []


@pytest.mark.skipif(not __import__("shutil").which("make"), reason="needs make")
def test_make_with_a_key_file_builds_outside_the_repository(tmp_path):
    fw = Path(__file__).resolve().parent.parent / "firmware"
    proc = subprocess.run(["make", "-C", str(fw), "tty"], capture_output=True, text=True)
    assert proc.returncode != 0 and "KEY=path/to/key-file is required" in proc.stderr
    proc = subprocess.run(["make", "-C", str(fw), f"KEY={os.environ['TVCFDI_KEY_FILE']}",
                           f"BUILD={fw / 'build'}", "tty"], capture_output=True, text=True)
    assert proc.returncode != 0 and "inside the repository" in proc.stderr and not (fw / "build").exists()
    build = tmp_path / "fw"
    subprocess.run(["make", "-C", str(fw), f"KEY={os.environ['TVCFDI_KEY_FILE']}", f"BUILD={build}", "tty"],
                   check=True, capture_output=True)
    assert (build / "tty_node").exists() and oct((build / "tvcfdi_key.h").stat().st_mode & 0o777) == "0o600"
    assert key_header(KEY) == (build / "tvcfdi_key.h").read_text()


@pytest.mark.parametrize("target", ["host", pytest.param("m7", marks=pytest.mark.skipif(
    not (__import__("shutil").which("qemu-system-arm") and __import__("shutil").which("arm-none-eabi-gcc")),
    reason="needs qemu-system-arm and arm-none-eabi-gcc"))])
def test_serial_device_refuses_forged_and_replayed_resets(target):
    """The tty program and the emulated Cortex-M7 (4 lanes): after a run, an
    attacker's replay of the run's reset and a forged one (written straight on
    lane 0, any sequence: resets are taken from any lane) change nothing and
    are counted; the FDI's outputs and the counters go on."""
    x = fault_inputs()[ONSET:ONSET + 200]
    link = SerialTransport(SPEC, target=target, timeout=20.0)
    try:
        data = bytes([link.lanes]) if link.lanes > 1 else b""
        f0 = link.auth.freshness                    # the run's reset takes this one
        run = link.run(x)
        ref = run_float32(fly_safe_design(load_config()), x)
        assert run.residuals.tobytes() == ref.residuals.tobytes()
        replay = link.auth.secure(CODEC.auth_id("reset"), data, freshness=f0)
        forged = Authenticator(os.urandom(32), SPEC.mac_bytes, freshness=1 << 30).secure(CODEC.auth_id("reset"),
                                                                                        data)
        for payload in (replay, forged):
            link.sers[0].write(CODEC.encode("reset", 0, payload))
        for _ in range(20):         # lanes run in parallel: a stats request on another lane may come first
            s = link.device_stats()
            if s["rx_stale"] + s["rx_auth"] == 2:
                break
        assert s["rx_stale"] == 1 and s["rx_auth"] == 1 and s["samples"] == len(x)
    finally:
        link.close()
