"""Corrupted, truncated, oversized, duplicated, reordered, unknown and lost
frames: rejected and counted by the C node and by the harness codec, and the
FDI state is left as if they never arrived."""
import numpy as np
import pytest

from codegen.c.frame_layer import render_dbc
from codegen.config import load_config
from sim_harness.verify.transports import CanCodec, SequenceCheck, SerialCodec, SerialStream
from sim_harness.verify.transports.node import NodeLibrary

SPEC = load_config().frames
CODEC = SerialCodec(SPEC)
ROWS = np.random.default_rng(3).normal(size=(6, 12)).astype(np.float32)


def frame(k, seq=None):
    return CODEC.encode("sample", k if seq is None else seq, CODEC.sample_payload(ROWS[k]))


def outputs(reply):
    return [CODEC.output_values(f.payload)[1:] for st, f in SerialStream(CODEC).feed(reply) if st == "rx_ok"]


@pytest.fixture(scope="module")
def node():
    return NodeLibrary(SPEC, "fdi")


def clean_run(node):
    node.reset()
    return outputs(b"".join(node.serial_bytes(frame(k)) for k in range(4)))


def flip(b, i):
    b = bytearray(b)
    b[i] ^= 0x10 if b[i] != 0x10 else 0x01
    return bytes(b)


BAD = {
    "rx_crc": lambda: flip(frame(1), 7),
    "rx_length": lambda: CODEC.encode("sample", 1, CODEC.sample_payload(ROWS[1])[:-4]),
    "rx_oversize": lambda: b"\x05" * (SPEC.max_encoded + 10) + b"\x00",
    "rx_framing": lambda: b"\x09\x01\x02\x00",
    "rx_version": lambda: __import__("cobs.cobs").cobs.encode(_raw(version=9)) + b"\x00",
    "rx_unknown": lambda: __import__("cobs.cobs").cobs.encode(_raw(type_=0x42)) + b"\x00",
    "rx_duplicate": lambda: frame(0, seq=0),
    "rx_reordered": lambda: frame(0, seq=0xFFF0),
}


def _raw(version=1, type_=1):
    import struct

    from crccheck.crc import Crc16CcittFalse
    raw = struct.pack("<BBH", version, type_, 1) + CODEC.sample_payload(ROWS[1])
    return raw + struct.pack("<H", Crc16CcittFalse.calc(raw))


@pytest.mark.parametrize("reason", sorted(BAD))
def test_bad_serial_frame_rejected_counted_state_intact(node, reason):
    want = clean_run(node)
    node.reset()
    reply = node.serial_bytes(frame(0)) + node.serial_bytes(BAD[reason]())
    reply += b"".join(node.serial_bytes(frame(k)) for k in range(1, 4))
    got = outputs(reply)
    stats = node.stats()
    assert stats[reason] == 1 and stats["rx_ok"] == 4 and stats["samples"] == 4
    assert len(got) == 4
    for (r1, s1), (r2, s2) in zip(got, want):
        assert r1.view(np.uint32).tolist() == r2.view(np.uint32).tolist() and s1.tolist() == s2.tolist()
    # the harness's codec says the same of the same bytes
    if reason not in ("rx_duplicate", "rx_reordered"):
        assert [st for st, _ in SerialStream(CODEC).feed(BAD[reason]())] == [reason]


def test_lost_frame_detected_from_the_sequence(node):
    node.reset()
    node.serial_bytes(frame(0) + frame(1) + frame(4, seq=4))
    assert node.stats()["rx_lost"] == 2 and node.stats()["rx_ok"] == 3
    check = SequenceCheck(16)
    assert [check.check(s) for s in (7, 8, 11, 11, 10)] == [
        ("rx_ok", 0), ("rx_ok", 0), ("rx_ok", 2), ("rx_duplicate", 0), ("rx_reordered", 0)]


def test_garbage_stream_never_crashes(node):
    node.reset()
    rng = np.random.default_rng(7)
    junk = bytes(rng.integers(0, 256, 20000, dtype=np.uint8))
    node.serial_bytes(junk + b"\x00")
    stats = node.stats()
    assert stats["samples"] <= 1 and sum(stats.rejected.values()) > 0
    node.reset()
    assert len(outputs(node.serial_bytes(frame(0)))) == 1


def test_bad_can_frames_rejected_and_counted(node):
    codec = CanCodec(SPEC, render_dbc(SPEC))
    node.reset()
    (fid, good), = codec.encode_values("input", 0, True, 0, ROWS[0][:6], lambda i: 0)
    (fid1, yaw), = codec.encode_values("input", 1, True, 0, ROWS[0][6:], lambda i: 0)
    cases = {"rx_crc": (fid, flip(good, 9)), "rx_length": (fid, good[:20]),
             "rx_oversize": (fid, good + bytes(32)), "rx_unknown": (0x7AB, good)}
    for reason, (i, d) in cases.items():
        assert node.can_frame(i, d) == []
        assert node.stats()[reason] == 1, reason
        assert codec.decode(i, d)[0] == reason
    assert node.can_frame(fid, good) == []           # pitch only: not yet a whole sample
    assert node.can_frame(fid, good) == [] and node.stats()["rx_duplicate"] == 1
    out = node.can_frame(fid1, yaw)
    assert len(out) == 2 and node.stats()["samples"] == 1
    (_, late), = codec.encode_values("input", 1, True, 0, ROWS[0][6:], lambda i: 12)
    assert node.can_frame(fid1, late) == [] and node.stats()["rx_reordered"] == 1


def test_can_control_commands_and_misdirected_stats(node):
    """An authentic reset is taken whatever its rolling counter and answered by
    every counter; an unknown command and a stats message sent to the FDI are
    counted as unknown."""
    from codegen.config.frames import STAT_NAMES
    from sim_harness.verify.transports.auth import Authenticator, load_key
    codec = CanCodec(SPEC, render_dbc(SPEC))
    auth = Authenticator(load_key(), SPEC.mac_bytes)
    node.reset()
    node.synchronise(auth)          # power-on: secured frames wait for a resynchronisation
    (fid, good), = codec.encode_values("input", 0, True, 0, ROWS[0][:6], lambda i: 0)
    node.can_frame(fid, good)
    for counter in (5, 5):                      # the same counter twice: both resets taken
        (cid, data), = codec.control_frames(True, "reset", lambda i: counter, auth)
        out = node.can_frame(cid, data)
        assert len(out) == len(STAT_NAMES)
        got = {}
        for i, d in out:
            st, layout, sig = codec.decode(i, d)
            assert st == "rx_ok" and layout.kind == "stats"
            got[STAT_NAMES[sig["stat_index"]]] = sig["value"]
        assert got == dict.fromkeys(STAT_NAMES, 0) | {"rx_ok": 1}
    cid = codec.message_id("control", 0, True)
    assert node.can_frame(*codec.secured_frames("control", True, 99, 0, lambda i: 6, auth)[0]) == []
    assert node.stats()["rx_unknown"] == 1
    assert node.can_frame(*codec.word_frame("stats", True, 0, 0, 0)) == []
    assert node.stats()["rx_unknown"] == 2
    out, n0 = [], node.stats()["rx_incomplete"]
    for i, d in codec.control_frames(False, "stats_request", lambda i: 0, auth):   # segments, same counter
        out += node.can_frame(i, d)
    assert out == [] and node.stats()["rx_incomplete"] == n0 + 2
    counters = iter(range(3))
    for i, d in codec.control_frames(False, "stats_request", lambda i: next(counters), auth):   # classic: 3 segments
        out += node.can_frame(i, d)
    assert len(out) == len(STAT_NAMES) and {i for i, _ in out} == {codec.message_id("stats", 0, False)}
    assert cid != codec.message_id("control", 0, False)
