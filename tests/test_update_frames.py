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
from sim_harness.verify import reference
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
    """In-range synthetic readings of every axis (float32), (n, 12)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    cols = []
    for a in range(2):
        i = 4.0 * np.sin(2 * np.pi * (3 + a) * t)
        cols += [i + 0.03 * rng.standard_normal(n), 1.1 * i, i + 0.5 * np.sin(2 * np.pi * 40 * t),
                 3.0 * np.sin(2 * np.pi * 1.5 * t + a), 0.05 * np.sin(2 * np.pi * 1.5 * t + a + 0.2),
                 0.0063 * np.sin(2 * np.pi * 1.5 * t + a)]
    return np.column_stack(cols).astype(np.float32)


def switched_reference(design, x, schedule):
    """float32 run of ``design`` whose residual coefficients of each axis switch
    to ``(term_b, res_a)`` from the schedule's sample on: ``schedule`` =
    [(sample, axis index, term_b, res_a)]. Same order of operations as the C
    (the start-up trims after the sections, as in the C)."""
    valid, held = reference._validated(design, x, np.float32)
    sig = reference._signals(design, held, np.float32)
    n = x.shape[0]
    cols = []
    for ai, ax in enumerate(design.axes):
        secs = [s for b in ax.banks for s in b.sections]
        tables = [(0, np.concatenate([s.float32()[0] for s in secs]), np.array([s.float32()[1] for s in secs]))]
        tables += sorted((k, tb, ta) for k, a, tb, ta in schedule if a == ai)
        t0 = 0
        for i, s in enumerate(secs):
            xs = [sig[(ax.name, r)] for r in ax.chain.routes[s.name]]
            nt = len(xs)
            acc = np.empty(n, np.float32)
            a_of = np.empty((n, 2), np.float32)
            for j, (k, tb, ta) in enumerate(tables):
                end = tables[j + 1][0] if j + 1 < len(tables) else n
                acc[k:end] = reference._fir_f32(tb[t0:t0 + nt], xs, s.order)[k:end]
                a_of[k:end] = ta[i]
            t0 += nt
            y = np.empty(n, np.float32)
            y1 = y2 = np.float32(0)
            for m in range(n):  # feedback taps up to the section's order, as the C
                r = acc[m] + a_of[m, 0] * y1 if s.order >= 1 else acc[m]
                r = r + a_of[m, 1] * y2 if s.order >= 2 else r
                y[m], y2, y1 = r, y1, r
            cols.append(y)
    res, window = reference.trim_residuals(design, np.column_stack(cols), valid,
                                           reference.trim_limits(design, np.float32))   # start-up trims
    return res, reference._status(design, res, valid, np.column_stack([sig[k] for k in design.signals]), window)


def updates_and_schedule(design, cfg):
    """Three records: axis 0 at sample 400, axis 1 at 700, a destabilising one for
    axis 0 at 900 (a negative stiffness: refused as implausible before the pole
    test could, axis 0 keeps the sample-400 coefficients)."""
    prog = design.axes[0].update
    v0 = {n: v * (1.15 if n in ("k_s", "R_m", "J_e") else 1.0) for n, v in cfg.axes["pitch"].items()}
    v1 = {n: v * (0.8 if n in ("d_s", "L_m", "b_e") else 1.0) for n, v in cfg.axes["yaw"].items()}
    bad = dict(v0, k_s=-v0["k_s"])
    upd = {400: [(0, v0)], 700: [(1, v1)], 900: [(0, bad)]}
    sched = []
    for k, recs in upd.items():
        for a, v in recs:
            tb, ta, verdict = coefficients.float32_table(prog, v)
            if verdict == coefficients.OK:
                sched.append((k, a, tb, ta))
    return upd, sched


def test_node_applies_updates_atomically_between_steps(design, cfg):
    from sim_harness.verify.transports.node import NodeLibrary
    node = NodeLibrary(SPEC)
    codec = SerialCodec(SPEC)
    x = inputs(1200)
    upd, sched = updates_and_schedule(design, cfg)
    auth = Authenticator(load_key(), SPEC.mac_bytes)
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
    want_res, want_status = switched_reference(design, x, sched)
    assert res.tobytes() == want_res.tobytes()
    assert np.array_equal(status, want_status)
    # the switch is visible: the run without updates differs from sample 400 on (pitch), 700 (yaw)
    plain, _ = switched_reference(design, x, [])
    assert np.array_equal(res[:400], plain[:400]) and not np.array_equal(res[400:700, :5], plain[400:700, :5])
    assert np.array_equal(res[:700, 5:], plain[:700, 5:]) and not np.array_equal(res[700:, 5:], plain[700:, 5:])


def test_can_parameter_frames_update_and_bad_crc_is_dropped(design, cfg):
    from sim_harness.verify.transports.node_build import generated_files
    from sim_harness.verify.transports.node import NodeLibrary
    node = NodeLibrary(SPEC)
    can = CanCodec(SPEC, generated_files()[f"{SPEC.name}.dbc"])
    codec = SerialCodec(SPEC)
    values = {n: v * 1.1 for n, v in cfg.axes["yaw"].items()}
    values["eta"] = min(values["eta"], 1.0)
    words = update.record_words(1, values)
    auth = Authenticator(load_key(), SPEC.mac_bytes)
    stats0 = node.stats()
    (fid, data), = can.parameter_frames(True, 0, words[0], lambda i: 0, auth)
    assert node.can_frame(fid, bytes([data[0] ^ 0xFF]) + data[1:]) == []    # CAN CRC-8 wrong: dropped
    assert node.stats()["rx_crc"] == stats0["rx_crc"] + 1
    for i, w in enumerate(words):
        (fid, data), = can.parameter_frames(True, i, w, lambda _, i=i: i, auth)
        assert node.can_frame(fid, data) == []
    node.step(np.zeros(12, np.float32))     # the update takes effect at this step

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
        for axis in (0, 1):
            name = design.axes[axis].name
            values = {n: v * math.exp(rng.uniform(-0.4, 0.4)) for n, v in cfg.axes[name].items()}
            values["eta"] = min(values["eta"], 1.0)
            assert link.update_parameters(axis, values) == "applied"
            link.register(0xFFFF)            # unknown index: counted, and a step boundary is not needed to read
            tb, ta, _ = coefficients.float32_table(design.axes[axis].update, values)
            words = [link.register(0x8000 + axis * 0x800 + j) for j in range(term_b, res_a + ta.size)]
            before = np.array(words, np.uint32)
            # not in force before a step: the active table is still the old one
            assert before.tobytes() != np.concatenate([tb.ravel(), ta.ravel()]).tobytes()
            link._await(link.write("sample", link.codec.sample_payload(np.zeros(12, np.float32))), "output")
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
        assert counts == {"applied": 0, "crc": 1, "version": 1, "incomplete": 0, "nonfinite": 1, "unstable": 0,
                          "index": 0, "rollback": 1, "implausible": 2}
        # interleaved with steps: residuals and status bit-identical to the switched Python run
        x = inputs(1200, seed=1)
        upd, sched = updates_and_schedule(design, cfg)
        run = link.run(x, updates=upd)
        assert run.received.all()
        assert [r for _, r in link.update_results] == ["applied", "applied", "implausible"]
        want_res, want_status = switched_reference(design, x, sched)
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
