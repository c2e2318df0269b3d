"""Parameter updates over the frames (docs/update.md): the node applies a
record between two steps, atomically, refuses bad CRC / version / destabilising
records and counts them; on the host node library, the host tty (serial) and
the emulated Cortex-M7 (serial, QEMU), against a Python float32 run that
switches coefficients at the same sample."""
from __future__ import annotations

import math
import shutil
import struct

import numpy as np
import pytest

from codegen.apps.fly_safe import fly_safe_design
from codegen.c import update
from codegen.discrete import coefficients
from codegen.config import load_config
from sim_harness.sim.simulator import simulate
from sim_harness.verify import reference
from sim_harness.verify.update_check import checked_run
from sim_harness.verify.transports.auth import Authenticator, load_key
from sim_harness.verify.transports.codec import CanCodec, SerialCodec, SerialStream

SPEC = load_config().frames


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.fixture(scope="module")
def design(cfg):
    return fly_safe_design(cfg)


def inputs(n, seed=0):
    """Fault-free readings of a simulated sine, both axes moving (float32), (n, 12):
    the FDI stays healthy, so a record's check lets it through."""
    log = simulate(None, experiment="sine", seed=seed, duration=n * 1e-3, progress=False, axes=("pitch", "yaw"))
    return np.ascontiguousarray(reference.firmware_inputs(fly_safe_design(load_config()), log)[:n], np.float32)


def switched_reference(design, x, schedule):
    """float32 run of ``design`` whose residual coefficients of each axis switch
    to ``(term_b, res_a)`` from the schedule's sample on (reference.run_float32_switched)."""
    return reference.run_float32_switched(design, x, schedule)


def updates(cfg):
    """Three records: axis 0 at sample 400, axis 1 at 700, a destabilising one for
    axis 0 at 900 (a negative stiffness: refused as implausible before the pole
    test could; axis 0's check of the sample-400 record goes on)."""
    v0 = {n: v * (1.15 if n in ("k_s", "R_m", "J_e") else 1.0) for n, v in cfg.axes["pitch"].items()}
    v1 = {n: v * (0.8 if n in ("d_s", "L_m", "b_e") else 1.0) for n, v in cfg.axes["yaw"].items()}
    return {400: [(0, v0)], 700: [(1, v1)], 900: [(0, dict(v0, k_s=-v0["k_s"]))]}


#: samples of the interleaved runs: axis 0's check ends, axis 1's is still in probation
N_RUN = 3600


def test_node_applies_updates_atomically_between_steps(design, cfg):
    from sim_harness.verify.transports.node import NodeLibrary
    node = NodeLibrary(SPEC)
    codec = SerialCodec(SPEC)
    x = inputs(N_RUN)
    upd = updates(cfg)
    auth = Authenticator(load_key(), SPEC.mac_bytes)
    node.synchronise(auth)          # power-on: secured frames wait for a resynchronisation
    seq, results = 0, []
    res = np.empty((x.shape[0], 10), np.float32)
    status = np.empty((x.shape[0], 4), np.uint32)
    for k in range(x.shape[0]):
        for axis, values in upd.get(k, ()):
            out = b""
            for i, w in enumerate(update.record_words(axis, values, revision=k)):
                out += node.serial_bytes(codec.secured("parameter", seq, struct.pack("<HI", i, w), auth))
                seq += 1
            (_st, f), = SerialStream(codec).feed(out)
            results.append(update.RESULTS[struct.unpack("<HI", f.payload)[1]])
        res[k], status[k] = node.step(x[k])
    assert results == ["applied", "applied", "implausible"]
    want_res, want_status, checked = checked_run(design, x, upd)
    ref_n, _, _ = update.check_windows(design)
    assert [(c.outcome, c.swap) for c in checked] == [("passed", 400 + ref_n), (None, 700 + ref_n), (None, None)]
    assert res.tobytes() == want_res.tobytes()
    assert np.array_equal(status, want_status)
    # the switch is visible: the run without updates differs from the swaps on, and not before
    plain, _ = switched_reference(design, x, [])
    p0, p1 = 400 + ref_n, 700 + ref_n
    assert np.array_equal(res[:p0, :5], plain[:p0, :5]) and not np.array_equal(res[p0:, :5], plain[p0:, :5])
    assert np.array_equal(res[:p1, 5:], plain[:p1, 5:]) and not np.array_equal(res[p1:, 5:], plain[p1:, 5:])


def test_can_parameter_frames_update_and_bad_crc_is_dropped(design, cfg):
    from sim_harness.verify.transports.node_build import generated_files
    from sim_harness.verify.transports.node import NodeLibrary
    node = NodeLibrary(SPEC)
    can = CanCodec(SPEC, generated_files()[f"{SPEC.name}.dbc"])
    codec = SerialCodec(SPEC)
    values = {n: v * (1.1 if n in ("k_s", "R_m", "b_e") else 1.0) for n, v in cfg.axes["yaw"].items()}
    words = update.record_words(1, values)
    auth = Authenticator(load_key(), SPEC.mac_bytes)
    node.synchronise(auth)
    stats0 = node.stats()
    (fid, data), = can.parameter_frames(True, 0, words[0], lambda i: 0, auth)
    assert node.can_frame(fid, bytes([data[0] ^ 0xFF]) + data[1:]) == []    # CAN CRC-8 wrong: dropped
    assert node.stats()["rx_crc"] == stats0["rx_crc"] + 1
    for i, w in enumerate(words):
        (fid, data), = can.parameter_frames(True, i, w, lambda _, i=i: i, auth)
        assert node.can_frame(fid, data) == []
    ref_n, _, _ = update.check_windows(design)
    for _ in range(ref_n + 1):              # the reference window (the FDI quiet on zeros), then the swap's step
        node.step(np.zeros(12, np.float32))

    def read(index):
        (_st, f), = SerialStream(codec).feed(node.serial_bytes(codec.secured("parameter", read.seq,
                                                                            struct.pack("<HI", index, 0), auth)))
        read.seq += 1
        return struct.unpack("<HI", f.payload)[1]
    read.seq = 0
    assert read(0x4000 + update.RESULTS.index("applied")) == 1
    term_b, res_a, _ = update.table_layout(design)
    tb, ta, _ = coefficients.float32_table(design.axes[1].update, values)
    got = np.array([read(0x8000 + 0x800 + j) for j in range(term_b, res_a + ta.size)], np.uint32)
    assert got.tobytes() == np.concatenate([tb.ravel(), ta.ravel()]).tobytes()


def _serial_check(target, design, cfg):
    from sim_harness.verify.transports.links import SerialTransport
    link = SerialTransport(SPEC, target=target, timeout=20.0)
    try:
        # bit-exact coefficients: the device's table after an update vs the Python generator
        link.reset()
        rng = np.random.default_rng(2)
        term_b, res_a, _ = update.table_layout(design)
        ref_n, _, _ = update.check_windows(design)
        limits = design.settings.update_limits
        for axis in (0, 1):
            name = design.axes[axis].name
            values = {n: v * (1 + rng.uniform(*limits[n])) for n, v in cfg.axes[name].items()}   # plausible
            values["eta"] = min(values["eta"], 1.0)
            assert link.update_parameters(axis, values) == "applied"
            link.register(0xFFFF)            # unknown index: counted, and a step boundary is not needed to read
            tb, ta, _ = coefficients.float32_table(design.axes[axis].update, values)
            words = [link.register(0x8000 + axis * 0x800 + j) for j in range(term_b, res_a + ta.size)]
            before = np.array(words, np.uint32)
            # not in force before the reference window's steps: the active table is still the old one
            assert before.tobytes() != np.concatenate([tb.ravel(), ta.ravel()]).tobytes()
            link.run(np.zeros((ref_n + 1, 12), np.float32), reset=False)
            words = [link.register(0x8000 + axis * 0x800 + j) for j in range(term_b, res_a + ta.size)]
            assert np.array(words, np.uint32).tobytes() == np.concatenate([tb.ravel(), ta.ravel()]).tobytes()
        # refusals, counted separately, old coefficients kept
        link.reset()
        v = dict(cfg.axes["pitch"])
        words = link.record(0, v)
        for i, w in enumerate(words[:-1]):
            link.register(i, w, reply=False)
        assert update.RESULTS[link.register(len(words) - 1, words[-1] ^ 0x10)] == "crc"
        w2 = update.record_words(0, v, version=9)
        for i, w in enumerate(w2[:-1]):
            link.register(i, w, reply=False)
        assert update.RESULTS[link.register(len(w2) - 1, w2[-1])] == "version"
        w3 = update.record_words(0, v, revision=1)      # axis 0 applied revision 1 before the reset
        for i, w in enumerate(w3[:-1]):
            link.register(i, w, reply=False)
        assert update.RESULTS[link.register(len(w3) - 1, w3[-1])] == "rollback"
        assert link.update_parameters(0, dict(v, k_s=-v["k_s"])) == "implausible"
        assert link.update_parameters(0, dict(v, L_g=3 * v["L_g"])) == "implausible"
        assert link.update_parameters(0, dict(v, J_e=math.nan)) == "nonfinite"
        counts = {n: link.register(0x4000 + k) for k, n in enumerate(update.RESULTS)}
        assert counts == dict.fromkeys(update.RESULTS, 0) | {"crc": 1, "version": 1, "nonfinite": 1, "rollback": 1,
                                                             "implausible": 2}
        # interleaved with steps: residuals and status bit-identical to the switched Python run
        x = inputs(N_RUN, seed=1)
        upd = updates(cfg)
        run = link.run(x, updates=upd)
        assert run.received.all()
        assert [r for _, r in link.update_results] == ["applied", "applied", "implausible"]
        want_res, want_status, _ = checked_run(design, x, upd)
        assert run.residuals.tobytes() == want_res.tobytes()
        assert np.array_equal(run.status, want_status)
        assert run.device["rx_crc"] == 0 and run.harness["rx_unknown"] == 0
    finally:
        link.close()


def test_serial_host_tty_update(design, cfg):
    _serial_check("host", design, cfg)


@pytest.mark.skipif(not (shutil.which("qemu-system-arm") and shutil.which("arm-none-eabi-gcc")),
                    reason="needs qemu-system-arm and arm-none-eabi-gcc")
def test_serial_m7_update_is_bit_exact(design, cfg):
    _serial_check("m7", design, cfg)
