"""The C API and tools under hostile input (issue 15, items 4 and 8): the
update register out of range, a truncated replay recording, and a forged
far-ahead serial sequence number."""
import shutil
import subprocess

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from codegen.c.build_rules import FLAGS
from codegen.config import load_config
from sim_harness.verify.transports import SequenceCheck, SerialCodec, SerialStream
from sim_harness.verify.transports.auth import Authenticator, load_key
from sim_harness.verify.transports.node_build import FDI_DIR
from sim_harness.verify.transports.node import NodeLibrary

SPEC = load_config().frames
CODEC = SerialCodec(SPEC)
P = "fdi_fly_safe"
SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-g"]

UPDATE_DRIVER = r"""
#include <stdio.h>
#include "fdi_fly_safe_update.h"

int main(void)
{
    static fdi_fly_safe_update_t u;
    static const uint32_t bad[] = {0xFFFFFFFFu, 0xFFFFFFFEu, 0x80000000u, 0x7FFFFFFFu,
                                   FDI_FLY_SAFE_RECORD_WORDS, FDI_FLY_SAFE_REG_COUNTER - 1u,
                                   FDI_FLY_SAFE_REG_COUNTER + FDI_FLY_SAFE_UPDATE_N_RESULTS,
                                   FDI_FLY_SAFE_REG_TABLE - 1u,
                                   FDI_FLY_SAFE_REG_TABLE + FDI_FLY_SAFE_TABLE_WORDS,
                                   FDI_FLY_SAFE_REG_TABLE + 0x800u * FDI_FLY_SAFE_N_AXES,
                                   0xFFFFFFFFu - FDI_FLY_SAFE_REG_COUNTER + 1u};
    uint32_t k, reply, n = (uint32_t)(sizeof bad / sizeof bad[0]);
    fdi_fly_safe_update_init(&u);
    for (k = 0u; k < n; ++k) {
        reply = 0u;
        if (fdi_fly_safe_update_word(&u, bad[k], 0xDEADBEEFu, &reply) != 1u || reply != 0xFFFFFFFFu) {
            printf("index 0x%08lx: not refused\n", (unsigned long)bad[k]);
            return 1;
        }
    }
    for (k = 0u; k < FDI_FLY_SAFE_RECORD_WORDS; ++k) {
        if (u.staged[k] != 0u) {
            printf("record word %lu staged\n", (unsigned long)k);
            return 1;
        }
    }
    printf("%lu\n", (unsigned long)u.count[FDI_FLY_SAFE_UPDATE_INDEX]);
    return 0;
}
"""


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
def test_update_word_refuses_every_index_out_of_range_without_touching_memory(tmp_path):
    """0xFFFFFFFF once wrapped ``index + 1u`` to 0 and wrote record[0xFFFFFFFF]."""
    (tmp_path / "drv.c").write_text(UPDATE_DRIVER)
    exe = tmp_path / "drv"
    subprocess.run(["gcc", *FLAGS["strict"], *FLAGS["host"], *SANITIZE, "-I", str(FDI_DIR), "-o", str(exe),
                    str(tmp_path / "drv.c"), str(FDI_DIR / f"{P}.c"), str(FDI_DIR / f"{P}_update.c"), "-lm"],
                   check=True, capture_output=True)
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.split() == ["11"]          # each refusal counted as an index error


@pytest.fixture(scope="module")
def replay(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay")
    exe = d / "replay"
    subprocess.run(["gcc", *FLAGS["strict"], *FLAGS["host"], *SANITIZE, "-I", str(FDI_DIR), "-o", str(exe),
                    str(FDI_DIR / f"{P}_replay.c"), str(FDI_DIR / f"{P}.c"), "-lm"], check=True, capture_output=True)
    return exe


def test_replay_refuses_a_partial_last_row_and_writes_no_output(replay, tmp_path):
    row = 4 * 2 * len(SPEC.inputs)
    x = np.random.default_rng(5).normal(size=(10, row // 4)).astype(np.float32).tobytes()
    (tmp_path / "full.f32").write_bytes(x)
    (tmp_path / "cut.f32").write_bytes(x + x[:row - 3])
    full = subprocess.run([str(replay), str(tmp_path / "full.f32"), str(tmp_path / "ok.bin")], capture_output=True)
    assert full.returncode == 0 and (tmp_path / "ok.bin").stat().st_size > 0
    out = tmp_path / "out.bin"
    bad = subprocess.run([str(replay), str(tmp_path / "cut.f32"), str(out)], capture_output=True, text=True)
    assert bad.returncode == 1 and "partial last row" in bad.stderr and f"{row - 3} of {row} bytes" in bad.stderr
    assert "after 10 rows" in bad.stderr and "cut.f32" in bad.stderr and not out.exists()


# -- item 4: the serial sequence window -----------------------------------------------------------
@pytest.fixture(scope="module")
def node():
    return NodeLibrary(SPEC, "fdi")


def sample(row, seq):
    return CODEC.encode("sample", seq, CODEC.sample_payload(row))


def answers(reply):
    """[(input sequence, residual bits, status)] of the output frames in ``reply``."""
    got = []
    for status, f in SerialStream(CODEC).feed(reply):
        if status == "rx_ok" and CODEC.names[f.type] == "output":
            seq, r, w = CODEC.output_values(f.payload)
            got.append((seq, r.view(np.uint32).tolist(), w.tolist()))
    return got


@pytest.fixture(scope="module")
def faulty_inputs():
    """1.2 s of the sine experiment with a 3 A bias on pitch i_meas_1 from 0.4 s."""
    import sim_harness as sh
    from codegen.config import load_config
    from codegen.apps.fly_safe import fly_safe_design as design_firmware
    from sim_harness.verify.reference import firmware_inputs, run_float32
    design = design_firmware(load_config())
    scen = {"scenario": {"name": "i_meas_1 bias"}, "fault": [
        {"axis": "pitch", "signal": "i_meas_1", "type": "bias", "magnitude": 3.0, "start_s": 0.4}]}
    x = np.ascontiguousarray(firmware_inputs(design, sh.simulate(scenario=scen, duration=1.2, progress=False)),
                             np.float32)
    return x, run_float32(design, x)


def test_forged_far_ahead_sequence_is_counted_and_dropped(node, faulty_inputs):
    """One forged sample frame (sequence +30000, valid CRC) amid a run with a
    3 A i_meas_1 fault: dropped and counted as rx_window; every genuine
    frame is still answered, bit-identical to the reference, which isolates
    the fault."""
    x, ref = faulty_inputs
    forged_at = 300
    node.reset()
    reply = b""
    for k in range(x.shape[0]):
        if k == forged_at:
            reply += node.serial_bytes(sample(np.full(x.shape[1], 1e3, np.float32), (k + 30000) & 0xFFFF))
        reply += node.serial_bytes(sample(x[k], k))
    got = answers(reply)
    stats = node.stats()
    assert stats["rx_window"] == 1 and stats["rx_reordered"] == 0 and stats["samples"] == x.shape[0]
    assert [s for s, _, _ in got] == list(range(x.shape[0]))
    assert np.array_equal(np.array([r for _, r, _ in got], np.uint32), ref.residuals.view(np.uint32))
    assert np.array_equal(np.array([w for _, _, w in got], np.uint32), ref.status)
    from codegen.discrete.evaluation import STATE_NAMES, status_field
    pitch_ps = ref.status[-1, 0]                    # pitch power-stage bank: faults (i_meas_1, i_meas_2, f1_PS)
    assert STATE_NAMES[int(status_field(pitch_ps, "state"))] == "isolated" and status_field(pitch_ps, "fault") == 0


def test_a_real_gap_longer_than_the_window_resynchronises(node):
    """A sender that jumps beyond the window for good (a long outage) is
    followed after ``resync_frames`` consecutive frames."""
    rows = np.random.default_rng(2).normal(size=(20, 2 * len(SPEC.inputs))).astype(np.float32)
    node.reset()
    jump = SPEC.sequence_window + 5000
    seqs = list(range(5)) + [jump + k for k in range(15)]
    got = answers(b"".join(node.serial_bytes(sample(r, s)) for r, s in zip(rows, seqs)))
    stats = node.stats()
    dropped = SPEC.resync_frames - 1
    assert stats["rx_window"] == dropped
    assert [s for s, _, _ in got] == seqs[:5] + seqs[5 + dropped:]


def test_forged_sequence_on_four_lanes(node):
    """The same forgery on lane 1 of four: dropped, the merge goes on."""
    lanes = 4
    rows = np.random.default_rng(4).normal(size=(12, 2 * len(SPEC.inputs))).astype(np.float32)
    node.reset()
    node.lane_bytes({0: CODEC.secured("reset", 0, bytes([lanes]), Authenticator(load_key(), SPEC.mac_bytes))})
    data = {k: b"" for k in range(lanes)}
    for k in range(12):
        seq = k + 1
        if k == 5:
            forged = (seq + 30000) & 0xFFFF
            forged += (seq - forged) % lanes                # on the lane whose turn it is
            data[seq % lanes] += sample(rows[k], forged & 0xFFFF)
        data[seq % lanes] += sample(rows[k], seq)
    replies, left = node.lane_bytes(data)
    got = [s for _, d in replies for s, _, _ in answers(d)]
    assert not left and got == list(range(1, 13))
    assert sum(node.lane_stats(k)["rx_window"] for k in range(lanes)) == 1


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 0xFFFF), min_size=1, max_size=40), st.integers(0, 0xFFFF))
def test_python_sequence_check_counts_as_the_c_node(node, steps, start):
    """Random serial sequences: the harness's SequenceCheck and the C node
    give the same counts of taken, duplicate, reordered, beyond-window and lost frames."""
    seqs, s = [], start
    for d in steps:                 # mostly small steps, some far jumps, some repeats
        s = (s + (d % 3 if d % 5 else d)) & 0xFFFF
        seqs.append(s)
    row = np.zeros(2 * len(SPEC.inputs), np.float32)
    node.reset()
    for s in seqs:
        node.serial_bytes(sample(row, s))
    c = node.stats()
    check = SequenceCheck(16, SPEC.sequence_window, SPEC.resync_frames)
    py = dict.fromkeys(("rx_ok", "rx_duplicate", "rx_reordered", "rx_window", "rx_lost"), 0)
    for s in seqs:
        status, lost = check.check(s)
        py[status] += 1
        py["rx_lost"] += lost
    assert {k: c[k] for k in py} == py


def test_harness_sequence_check_drops_a_forged_output_and_keeps_the_stream():
    """The harness side (output frames from the device): one forged +30000,
    then the genuine sequence goes on being taken."""
    check = SequenceCheck(16, SPEC.sequence_window, SPEC.resync_frames)
    got = [check.check(s)[0] for s in (0, 1, 2, 30003, 3, 4, 5)]
    assert got == ["rx_ok"] * 3 + ["rx_window"] + ["rx_ok"] * 3
    unbounded = SequenceCheck(16)                     # the old check: locked out by the forgery
    assert [unbounded.check(s)[0] for s in (0, 1, 2, 30003, 3, 4, 5)][4:] == ["rx_reordered"] * 3
