"""Serial lanes (docs/frames.md, Lanes): frame sequence s travels on lane
s mod lanes and the node takes frames in sequence order, whatever order the
lanes deliver them in; lost, duplicated, reordered and misplaced frames are
rejected and counted on their lane, and the FDI state is as if they never
arrived."""
import numpy as np
import pytest

from codegen.config import load_config
from sim_harness.verify.transports import SerialCodec, SerialStream
from sim_harness.verify.transports.auth import Authenticator, load_key
from sim_harness.verify.transports.node import NodeLibrary
from sim_harness.verify.transports.verify import verify_inputs

SPEC = load_config().frames
CODEC = SerialCodec(SPEC)
AUTH = Authenticator(load_key(), SPEC.mac_bytes)    # the test key; its freshness only grows
ROWS = np.random.default_rng(11).normal(size=(13, 12)).astype(np.float32)
LANES = 4


@pytest.fixture(scope="module")
def node():
    return NodeLibrary(SPEC, "fdi")


def sample(k, seq=None):
    """Sample k as frame sequence k + 1 (sequence 0 is the reset)."""
    return CODEC.encode("sample", k + 1 if seq is None else seq, CODEC.sample_payload(ROWS[k]))


def reset_lanes(node, lanes=LANES):
    node.reset()
    node.synchronise(AUTH)          # power-on: secured frames wait for a resynchronisation
    out, _ = node.lane_bytes({0: CODEC.secured("reset", 0, bytes([lanes]), AUTH)})
    assert [ln for ln, _ in out] == [0]


def striped(frames, lanes=LANES):
    """{lane: bytes} of (seq, frame) pairs, each on lane seq mod lanes."""
    out = {k: b"" for k in range(lanes)}
    for seq, f in frames:
        out[seq % lanes] += f
    return out


def outputs(replies):
    """[(input sequence, residual bits, status)] of output frames, in reply order."""
    got = []
    for _, data in replies:
        for st, f in SerialStream(CODEC).feed(data):
            if st == "rx_ok" and CODEC.names[f.type] == "output":
                seq, r, w = CODEC.output_values(f.payload)
                got.append((seq, r.view(np.uint32).tolist(), w.tolist()))
    return got


def single_lane(node, rows):
    """Outputs of ``rows`` (sample indices) through one lane, in order."""
    node.reset()
    out = node.serial_bytes(b"".join(sample(k, seq=i) for i, k in enumerate(rows)))
    return [(r, s) for _, r, s in outputs([(0, out)])]


def test_lanes_taken_in_sequence_order_whatever_the_delivery(node):
    want = single_lane(node, range(12))
    reset_lanes(node)
    lanes = striped([(k + 1, sample(k)) for k in range(12)])
    # the last lane first and whole, then the others: the node holds frames out of turn
    out, left = node.lane_bytes({3: lanes[3]})
    assert out == [] and left                          # lane 3 holds its first frame, the rest unread
    out2, left2 = node.lane_bytes({**left, 0: lanes[0], 1: lanes[1], 2: lanes[2]})
    assert not left2
    got = outputs(out + out2)
    assert [s for s, _, _ in got] == list(range(1, 13))
    assert [(r, s) for _, r, s in got] == want
    assert all(ln == seq % LANES for (ln, _), (seq, _, _) in zip(out + out2, got))
    for k in range(LANES):
        st = node.lane_stats(k)
        assert st["samples"] == 3 and st["tx_frames"] == 3 + (k == 0) and not st.rejected
    assert node.stats()["samples"] == 12


@pytest.mark.parametrize("damage", ["crc", "missing"])
def test_frame_lost_on_one_lane_counted_there_and_skipped(node, damage):
    lost = 5                                            # sample 5: sequence 6, lane 2
    want = single_lane(node, [k for k in range(12) if k != lost])
    reset_lanes(node)
    frames = [(k + 1, sample(k)) for k in range(12)]
    if damage == "crc":
        bad = bytearray(frames[lost][1])
        bad[9] ^= 0x10 if bad[9] != 0x10 else 0x01
        frames[lost] = (lost + 1, bytes(bad))
    else:
        del frames[lost]
    out, left = node.lane_bytes(striped(frames))
    assert not left
    got = outputs(out)
    assert [s for s, _, _ in got] == [k + 1 for k in range(12) if k != lost]
    assert [(r, s) for _, r, s in got] == want        # the FDI state as if it never arrived
    lane = (lost + 1) % LANES
    st = node.lane_stats(lane)
    assert st["rx_lost"] == 1 and st["samples"] == 2
    assert st["rx_crc"] == (damage == "crc")
    assert all(node.lane_stats(k)["rx_lost"] == 0 for k in range(LANES) if k != lane)


def test_duplicate_reordered_and_misplaced_frames_counted_on_their_lane(node):
    want = single_lane(node, range(8))
    reset_lanes(node)
    frames = [(k + 1, sample(k)) for k in range(8)]
    lanes = striped(frames)
    lanes[1] += sample(4, seq=5) + sample(0, seq=0xFFF1)   # lane 1: its last frame again, one from long ago
    lanes[2] += sample(3, seq=7)                           # sequence 7 belongs on lane 3
    lanes[1] += sample(8, seq=9)                           # next in turn on lane 1: taken
    out, left = node.lane_bytes(lanes)
    assert not left
    got = outputs(out)
    assert [s for s, _, _ in got] == list(range(1, 10))
    assert [(r, s) for _, r, s in got[:8]] == want
    assert node.lane_stats(1)["rx_duplicate"] == 1 and node.lane_stats(1)["rx_reordered"] == 1
    assert node.lane_stats(2)["rx_unknown"] == 1 and node.lane_stats(3)["rx_unknown"] == 0
    total = node.stats()
    assert total["rx_duplicate"] == 1 and total["rx_reordered"] == 1 and total["samples"] == 9


def test_reset_sets_lane_count_and_rejects_bad_ones(node):
    node.reset()
    node.synchronise(AUTH)
    out, _ = node.lane_bytes({0: CODEC.secured("reset", 0, bytes([3]), AUTH)})
    assert out == [] and node.stats()["rx_unknown"] == 1
    out, _ = node.lane_bytes({0: CODEC.secured("reset", 0, bytes([2]), AUTH)})
    assert len(out) == 1
    # with 2 lanes, lane 1 carries the odd sequences; a frame on an unused lane is rejected
    out, _ = node.lane_bytes({2: sample(1, seq=2), 1: sample(0, seq=1)})
    assert [s for s, _, _ in outputs(out)] == [1] and node.lane_stats(2)["rx_unknown"] == 1
    # a stats request with a lane number answers that lane's counters
    out, _ = node.lane_bytes({0: CODEC.secured("stats_request", 2, bytes([1]), AUTH)})
    (_, data), = out
    (st, f), = SerialStream(CODEC).feed(data)
    assert CODEC.stats_values(f.payload)["samples"] == 1 and CODEC.stats_values(f.payload)["tx_frames"] == 1
    assert [s for s, _ in SerialStream(CODEC).feed(CODEC.encode("reset", 0, b"\x01\x02"))] == ["rx_length"]


@pytest.mark.parametrize("lanes", [2, 4])
def test_host_tty_program_over_lanes_bit_identical(lanes):
    from test_transport_cases import sine_with_faults
    x = sine_with_faults(5.0)[:1500]
    v = verify_inputs(x, "serial", lanes=lanes)
    assert v.bit_exact, v.report()
    r = v.run
    assert len(r.lanes) == lanes and len(r.device_lanes) == lanes
    assert sum(d["samples"] for d in r.device_lanes) == r.device["samples"] == x.shape[0]
    for k in range(lanes):
        assert r.lanes[k]["samples"] == r.device_lanes[k]["samples"] > 0
        assert not r.lanes[k].rejected and not r.device_lanes[k].rejected and r.lanes[k]["rx_lost"] == 0


def test_sample_lost_on_the_wire_end_to_end_over_lanes():
    """The harness drops one sample frame on its way to the host tty node (4
    lanes): the node counts it lost on that lane and goes on at once (the
    lane's next frame shows the gap), the harness reports that sample as not
    answered, and every later output equals the FDI run without that sample."""
    from test_transport_cases import sine_with_faults

    from codegen.config import load_config
    from codegen.apps.fly_safe import fly_safe_design
    from sim_harness.verify.reference import run_float32
    from sim_harness.verify.transports.links import SerialTransport

    x = sine_with_faults(5.0)[:600]
    dropped = 250

    class Lossy(SerialTransport):
        def write(self, type_name, payload=b""):
            if type_name == "sample" and self.tx_seq == dropped + 1:   # sequence 0 is the reset
                lane = self.tx_seq % self.lanes
                self.tx_seq += 1
                return lane
            return super().write(type_name, payload)

    t = Lossy(SPEC, target="host", lanes=LANES, timeout=2.0)
    try:
        run = t.run(x)
    finally:
        t.close()
    lane = (dropped + 1) % LANES
    assert np.flatnonzero(~run.received).tolist() == [dropped]
    assert run.harness["rx_lost"] == 1 and run.lanes[lane]["rx_lost"] == 1   # its output never came
    assert run.device["rx_lost"] == 1 and run.device_lanes[lane]["rx_lost"] == 1
    assert sum(d["rx_lost"] for d in run.device_lanes) == 1
    assert run.device["samples"] == x.shape[0] - 1
    ref = run_float32(fly_safe_design(load_config()), np.delete(x, dropped, axis=0))
    keep = np.delete(np.arange(x.shape[0]), dropped)
    assert np.array_equal(run.residuals[keep].view(np.uint32), ref.residuals.view(np.uint32))
    assert np.array_equal(run.status[keep], ref.status)
