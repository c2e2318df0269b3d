"""Freshness, resynchronisation and persistence of the secured frames (issue
23 items 5-7, docs/frames.md Resynchronisation and Persistence): an exhausted
counter is recovered by an authenticated challenge-response, whose replay is
refused; the freshness state and the records' revisions survive a power
cycle, so frames captured before it are refused after it; revisions are
range-checked and a maxed-out one can be cleared, authenticated."""
from __future__ import annotations

import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from codegen.c import update
from codegen.c.frame_layer import render_dbc
from codegen.config import load_config
from sim_harness.verify.transports.auth import Authenticator, check_freshness, load_key
from sim_harness.verify.transports.codec import CanCodec, SerialCodec, SerialStream
from sim_harness.verify.transports.links import CanTransport, SerialTransport, TransportError
from sim_harness.verify.transports.node import NodeLibrary

ROOT = Path(__file__).resolve().parent.parent
CFG = load_config()
SPEC = CFG.frames
CODEC = SerialCodec(SPEC)
CAN = CanCodec(SPEC, render_dbc(SPEC))
KEY = load_key()
TOP = 0xFFFFFFFF


def auth(freshness=1):
    return Authenticator(KEY, SPEC.mac_bytes, freshness)


class Link:
    """A serial conversation with a node library: one lane, sequence numbers in order."""

    def __init__(self, node, a):
        self.node, self.a, self.seq = node, a, 0

    def frame(self, type_name, data=b"", freshness=None):
        self.seq += 1
        return CODEC.secured(type_name, self.seq, data, self.a, freshness)

    def send(self, frame):
        return SerialStream(CODEC).feed(self.node.serial_bytes(frame))

    def reset(self):
        got = self.send(self.frame("reset"))
        return bool(got) and CODEC.names[got[0][1].type] == "stats"

    def register(self, index, word=0):
        """A register access; its reply word, or None (no reply: refused or a record write)."""
        got = self.send(self.frame("parameter", struct.pack("<HI", index, word)))
        return struct.unpack("<HI", got[0][1].payload)[1] if got else None

    def record(self, axis, values, revision):
        """Send a parameter record; (result name or None, the frames sent)."""
        frames = [self.frame("parameter", struct.pack("<HI", i, w))
                  for i, w in enumerate(update.record_words(axis, values, revision=revision))]
        replies = [self.send(f) for f in frames]
        last = replies[-1]
        return (update.RESULTS[struct.unpack("<HI", last[0][1].payload)[1]] if last else None), frames


@pytest.fixture()
def store(tmp_path):
    return tmp_path / "node.store"


@pytest.fixture(scope="module")
def lib_path():
    from sim_harness.verify.transports.node_build import host_library
    return host_library("fdi")


def new_node(lib_path, store=None):
    return NodeLibrary(SPEC, "fdi", path=lib_path, store=store)


# -- item 5: freshness exhaustion and the resynchronisation ---------------------------------

def test_an_exhausted_counter_is_recovered_by_a_resynchronisation(lib_path):
    """One authentic frame at 0xFFFFFFFF: every later genuine reset, stats
    request and record is stale, until the authenticated challenge-response
    starts a new epoch at a counter the sender chose."""
    node, a = new_node(lib_path), auth()
    link = Link(node, a)
    node.synchronise(a)
    assert link.reset()
    assert link.send(link.frame("stats_request", freshness=TOP))      # taken: the counter is used up
    assert node.challenge(a).last == TOP
    before = node.stats()["rx_stale"]
    assert not link.reset() and link.register(0x4000) is None
    assert link.record(0, CFG.axes["pitch"], 1)[0] is None
    assert node.stats()["rx_stale"] - before == 2 + update.RECORD_WORDS
    done = node.synchronise(a, last=0)                       # back in step: a new epoch, counter 0
    assert done.synced and done.last == 0 and a.epoch == done.epoch
    a.freshness = 1
    assert link.reset() and link.register(0x4000) == 0       # taken again
    assert link.record(0, CFG.axes["pitch"], 1)[0] == "applied"


def test_node_at_the_top_takes_the_last_counter_then_refuses(lib_path):
    node, a = new_node(lib_path), auth()
    link = Link(node, a)
    node.synchronise(a, last=TOP - 1)
    a.freshness = TOP
    assert link.reset()                                      # counter 0xFFFFFFFF: the last of the epoch
    with pytest.raises(ValueError, match="counter is used up"):
        a.secure(1, b"")
    assert link.send(link.frame("reset", freshness=TOP)) == []
    assert node.stats()["rx_stale"] == 1


def test_replayed_forged_or_misdirected_resynchronisation_is_refused(lib_path, store):
    """A captured sync, replayed after it was taken (also after a power cycle),
    is stale; one signed with another key is not authentic; one naming
    another epoch (a later one, to skip ahead) is stale; frames of the
    earlier epoch are not authentic in the new one; nothing of it moves the
    epoch or the counter."""
    node, a = new_node(lib_path, store), auth()
    link = Link(node, a)
    nonce = 0x1234
    first = CODEC.answer(a, SerialStream(CODEC).feed(node.serial_bytes(CODEC.challenge(nonce)))[0][1].payload,
                         nonce)
    sync = CODEC.sync(a, first.epoch, 0)
    answer = node.serial_bytes(sync)
    assert CODEC.answer(a, SerialStream(CODEC).feed(answer)[0][1].payload, nonce).epoch == first.epoch + 1
    a.epoch, a.freshness = first.epoch + 1, 1
    old_epoch_frame = CODEC.secured("stats_request", 5, b"", Authenticator(KEY, SPEC.mac_bytes, 50,
                                                                          epoch=first.epoch))
    assert link.reset()
    state = node.challenge(a)
    stale0, auth0 = node.stats()["rx_stale"], node.stats()["rx_auth"]
    assert node.serial_bytes(sync) == b""                                     # replayed: stale
    assert node.serial_bytes(CODEC.sync(a, state.epoch + 5, 0)) == b""          # another epoch: stale
    forger = Authenticator(os.urandom(32), SPEC.mac_bytes)
    assert node.serial_bytes(CODEC.sync(forger, state.epoch, 0)) == b""        # another key
    assert node.serial_bytes(old_epoch_frame) == b""                         # an earlier epoch's MAC
    s = node.stats()
    assert s["rx_stale"] - stale0 == 2 and s["rx_auth"] - auth0 == 2
    now = node.challenge(a)
    assert (now.epoch, now.last) == (state.epoch, state.last)
    node.power_cycle()
    assert node.serial_bytes(sync) == b"" and node.stats()["rx_stale"] == 1   # after a power cycle too
    assert node.challenge(a).epoch == state.epoch


def test_forged_challenge_answer_is_refused_by_the_harness(lib_path):
    """The harness checks the answer's MAC and nonce: a replayed answer (another
    nonce) and one under another key are refused."""
    node, a = new_node(lib_path), auth()
    reply = SerialStream(CODEC).feed(node.serial_bytes(CODEC.challenge(7)))[0][1].payload
    assert CODEC.answer(a, reply, 7).epoch == 0
    with pytest.raises(ValueError, match="replayed"):
        CODEC.answer(a, reply, 8)
    with pytest.raises(ValueError, match="not authentic"):
        CODEC.answer(Authenticator(os.urandom(32), SPEC.mac_bytes), reply, 7)


@pytest.mark.parametrize("fd", [True, False])
def test_can_resynchronisation_and_its_replay(lib_path, fd):
    node, a = new_node(lib_path), auth()
    counters = {}

    def counter(fid):
        counters[fid] = (counters.get(fid, -1) + 1) & 0xF
        return counters[fid]

    def words(frames):
        got = {}
        for f in frames:
            for fid, data in node.can_frame(*f):
                st, layout, sig = CAN.decode(fid, data)
                assert st == "rx_ok" and layout.kind == "stats"
                got[sig["stat_index"]] = int(sig["value"])
        return got
    replies = [r for f in CAN.control_frames(fd, "reset", counter, a) for r in node.can_frame(*f)]
    assert replies == [] and node.stats()["rx_stale"] == 1                  # not synchronised yet
    first = CAN.answer(fd, a, words(CAN.challenge_frames(fd, 99, counter)), 99)
    assert not first.synced
    sync = CAN.sync_frames(fd, a, first.epoch, a.freshness - 1, counter)
    done = CAN.answer(fd, a, words(sync), 99)
    assert done.synced and done.epoch == first.epoch + 1
    a.epoch = done.epoch
    assert len(words(CAN.control_frames(fd, "reset", counter, a))) == len(STAT_COUNTERS)
    stale = node.stats()["rx_stale"]
    assert words(sync) == {}                                  # the same sync again: stale
    assert node.stats()["rx_stale"] == stale + 1


STAT_COUNTERS = __import__("codegen.config.frames", fromlist=["STAT_NAMES"]).STAT_NAMES


def test_python_senders_refuse_freshness_without_room():
    with pytest.raises(ValueError, match="leaves 1 counter values, the run needs 2"):
        check_freshness(TOP, 2)
    for bad in (0, -1, TOP + 1, True, 1.0):
        with pytest.raises(ValueError):
            check_freshness(bad)
    with pytest.raises(ValueError, match="freshness 4294967295: leaves 1"):
        CanTransport(SPEC, freshness=TOP)
    with pytest.raises(ValueError, match="freshness 4294967294: leaves 2 counter values, the run needs 6"):
        SerialTransport(SPEC, target="m7", lanes=4, freshness=TOP - 1)


def test_cli_refuses_freshness_without_room_before_sending():
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "tvcfdi.main", "verify", "--transport", "can",
                           "--freshness", str(TOP), "--duration", "0.1"],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 2, proc.stderr
    assert "freshness 4294967295: leaves 1 counter values" in proc.stderr and "Traceback" not in proc.stderr
    assert "EQUIVALENT" not in proc.stdout


# -- item 6: persistence across a power cycle -------------------------------------------------

def _values(scale):
    return {n: v * (scale if n == "k_s" else 1.0) for n, v in CFG.axes["pitch"].items()}


def test_captured_record_is_refused_after_a_power_cycle(lib_path, store):
    """Revision 2 captured, revision 3 applied, power cycle, revision 2 replayed:
    refused frame by frame (stale: the freshness came back from the store);
    the revision came back too: the genuine sender's revision 2 is a rollback."""
    node, a = new_node(lib_path, store), auth()
    link = Link(node, a)
    node.synchronise(a)
    assert link.reset()
    result, rev2 = link.record(0, _values(1.05), 2)
    assert result == "applied"
    assert link.record(0, _values(1.10), 3)[0] == "busy"          # revision 2's post-update check runs
    assert link.reset()                                             # ends it; the revision stays
    assert link.record(0, _values(1.10), 3)[0] == "applied"
    node.power_cycle()
    state = node.challenge(a)
    assert state.synced and state.state & 2 and state.last >= a.freshness - 1      # restored, no resync
    for f in rev2:
        assert node.serial_bytes(f) == b""
    assert node.stats()["rx_stale"] == len(rev2) and node.stats()["rx_ok"] == 1       # the challenge
    link.seq = 100
    a.freshness = state.last + 1
    assert link.reset()
    assert link.register(0x4000 + update.RESULTS.index("applied")) == 0          # nothing applied since power-on
    assert link.record(0, _values(1.05), 2)[0] == "rollback"
    assert link.record(0, _values(1.05), 4)[0] == "applied"


def test_without_a_restored_state_secured_frames_wait_for_a_resynchronisation(lib_path, store):
    node, a = new_node(lib_path, store), auth()              # no file yet: nothing to restore
    link = Link(node, a)
    assert not node.challenge(a).synced
    assert not link.reset() and node.stats()["rx_stale"] == 1
    node.synchronise(a)
    assert link.reset()
    store.write_bytes(b"\xff" * store.stat().st_size)         # an erased store: nothing valid
    node.power_cycle()
    assert not node.challenge(a).synced and not link.reset()


def test_a_torn_store_falls_back_to_the_other_slot(lib_path, store):
    """A store interrupted by a power loss leaves its slot torn: the node takes
    the other (older) slot. The frame that asked for the torn store was not
    acted on (the node stores first), so the older state is the true one: its
    ceiling still covers every frame taken, its revision is the last applied."""
    node, a = new_node(lib_path, store), auth()
    link = Link(node, a)
    node.synchronise(a)                                       # store 1 (slot 1)
    assert link.reset()
    assert link.record(0, _values(1.05), 2)[0] == "applied"   # store 2 (slot 0): revision 2
    assert link.reset()                                       # ends its post-update check
    result, rev3 = link.record(0, _values(1.1), 3)            # store 3 (slot 1): revision 3 ...
    assert result == "applied"
    raw = bytearray(store.read_bytes())
    raw[len(raw) // 2 + 20] ^= 0x40                           # ... torn, as by a power loss during it
    store.write_bytes(bytes(raw))
    node.power_cycle()
    back = node.challenge(a)
    assert back.synced and back.epoch == a.epoch and back.last >= a.freshness - 1
    for f in rev3:
        assert node.serial_bytes(f) == b""                    # every frame taken before: stale
    assert node.stats()["rx_stale"] == len(rev3)
    a.freshness, link.seq = back.last + 1, 1000
    assert link.record(0, _values(1.05), 2)[0] == "rollback"
    assert link.record(0, _values(1.1), 3)[0] == "applied"    # revision 3 had not been acted on


def test_tty_program_keeps_its_state_in_its_store(store):
    """The host tty program with --store: a second process on the same file is the
    same node after a power cycle (restored epoch and counter, revisions)."""
    link = SerialTransport(SPEC, target="host", store=store, timeout=20.0)
    try:
        link.reset()
        assert link.update_parameters(0, _values(1.05)) == "applied"      # revision 1
        epoch, used = link.auth.epoch, link.auth.freshness
    finally:
        link.close()
    link = SerialTransport(SPEC, target="host", store=store, timeout=20.0, freshness=used + 1000)
    try:
        nonce = 5
        link.sers[0].write(CODEC.challenge(nonce))
        got = CODEC.answer(link.auth, link._await(0, "challenge").payload, nonce)
        assert got.synced and got.state & 2 and got.epoch == epoch and got.last >= used - 1
        link.reset()                                       # resynchronises: the next epoch
        assert link.auth.epoch == epoch + 1
        assert link.update_parameters(0, _values(1.05)) == "rollback"     # revision 1 again: persisted
    finally:
        link.close()


# -- item 7: revisions ---------------------------------------------------------------------------

def test_revisions_are_range_checked():
    for bad in (-1, 0, 2 ** 32, 2 ** 32 + 7, True, 1.5):
        with pytest.raises(ValueError, match="revision"):
            update.record_words(0, CFG.axes["pitch"], revision=bad)
    assert update.record_words(0, CFG.axes["pitch"], revision=TOP)[1] == TOP
    with pytest.raises(ValueError, match="axis 256"):
        update.record_words(256, CFG.axes["pitch"])
    with pytest.raises(ValueError, match="revision 0"):
        SerialTransport(SPEC, revision=0)


def test_a_maxed_out_revision_is_cleared_by_an_authenticated_register(lib_path, store):
    node, a = new_node(lib_path, store), auth()
    link = Link(node, a)
    node.synchronise(a)
    assert link.record(0, _values(1.05), TOP)[0] == "applied"
    assert link.record(0, _values(1.1), 5)[0] == "rollback"                  # stuck
    link.seq += 1
    forged = CODEC.secured("parameter", link.seq, struct.pack("<HI", update.REG_CLEAR_REVISION, 0),
                           Authenticator(os.urandom(32), SPEC.mac_bytes, 10 ** 6, epoch=a.epoch))
    assert node.serial_bytes(forged) == b""                                   # not authentic: refused
    assert link.record(0, _values(1.1), 5)[0] == "rollback"
    assert update.RESULTS[link.register(update.REG_CLEAR_REVISION, 7)] == "version"    # no axis 7
    assert update.RESULTS[link.register(update.REG_CLEAR_REVISION, 0)] == "cleared"
    node.power_cycle()                                                        # the clear was stored
    a.freshness = node.challenge(a).last + 1
    link.seq = 1000
    assert link.record(0, _values(1.1), 5)[0] == "applied"
    assert link.record(1, CFG.axes["yaw"], 1)[0] == "applied"                 # the other axis untouched


# -- the Teensy sketch's EEPROM store ----------------------------------------------------------------

@pytest.mark.skipif(not __import__("shutil").which("g++"), reason="needs g++")
def test_teensy_sketch_keeps_the_state_in_its_eeprom(tmp_path):
    """The generated sketch's persistence hooks (EEPROM.get/put, against a RAM
    stand-in of the Teensy's EEPROM emulation) linked with the node into a host
    library: the power-cycle replay of a captured record is refused, the
    revision comes back."""
    from sim_harness.verify.transports.auth import key_header
    from sim_harness.verify.transports.node_build import FDI_DIR, FRAMES_DIR
    stubs = ROOT / "tests" / "stubs"
    (tmp_path / "tvcfdi_key.h").write_text(key_header(KEY))
    objs = []
    for src in [*sorted(FRAMES_DIR.glob("*.c")), FDI_DIR / "fdi_fly_safe.c", FDI_DIR / "fdi_fly_safe_update.c"]:
        obj = tmp_path / (src.stem + ".o")
        subprocess.run(["gcc", "-std=c99", "-O2", "-ffp-contract=off", "-fPIC", "-Wall", "-Wextra", "-Werror",
                        '-DTVCFDI_KEY_HEADER="tvcfdi_key.h"', "-I", str(tmp_path), "-I", str(FRAMES_DIR),
                        "-I", str(FDI_DIR), "-c", "-o", str(obj), str(src)], check=True)
        objs.append(obj)
    ino = (FDI_DIR / "sketch" / "fly_safe" / "fly_safe.ino").read_text()
    head = "/* ---------------------------------------------------------------------------\n * Persistence hooks"
    assert ino.count(head) == 1, "the sketch's persistence section (its last) moved"
    section = tmp_path / "persistence.cpp"           # the section verbatim, as the sketch says it is self-contained
    section.write_text("#include <stdint.h>\n" + ino[ino.index(head):])
    obj = tmp_path / "persistence.o"
    subprocess.run(["g++", "-std=gnu++17", "-O2", "-fPIC", "-Wall", "-Wextra", "-Werror", "-I", str(stubs),
                    "-c", "-o", str(obj), str(section)], check=True)
    objs.append(obj)
    lib = tmp_path / "libsketch_node.so"
    subprocess.run(["g++", "-shared", "-o", str(lib), *map(str, objs), "-lm"], check=True)
    nm = subprocess.run(["nm", "-D", "--defined-only", str(lib)], capture_output=True, text=True).stdout
    assert " T tf_persist_load" in nm and " T tf_persist_store" in nm      # the sketch's, not the weak defaults
    node, a = NodeLibrary(SPEC, "fdi", path=lib), auth()
    link = Link(node, a)
    assert not node.challenge(a).synced                   # a blank EEPROM: nothing to restore
    node.synchronise(a)
    assert link.reset()
    result, rev2 = link.record(0, _values(1.05), 2)
    assert result == "applied" and link.reset()          # the reset ends revision 2's post-update check
    assert link.record(0, _values(1.1), 3)[0] == "applied"
    node.power_cycle()
    state = node.challenge(a)
    assert state.synced and state.state & 2
    for f in rev2:
        assert node.serial_bytes(f) == b""
    a.freshness, link.seq = state.last + 1, 100
    assert link.record(0, _values(1.05), 2)[0] == "rollback"
