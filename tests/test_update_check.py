"""Records that are plausible and still blind the FDI (issue 23 item 8,
docs/update.md): the limits come from what the diagnosis tolerates, relative
to the identified values (L_a -10 % is refused now), and the node checks a
record's coefficients against the FDI's fault-free level before it, rolling
them back when the bank starts alarming; the Python mirror
(sim_harness.verify.update_check) gives the same residuals, status words and
outcomes bit for bit."""
from __future__ import annotations

import math
import struct
import subprocess
import tomllib
from pathlib import Path

import numpy as np
import pytest

from codegen.apps.fly_safe import fly_safe_design
from codegen.c import update
from codegen.config import ConfigError, load_config
from codegen.config.fdi import parse_fdi
from sim_harness.sim.simulator import simulate
from sim_harness.verify.reference import firmware_inputs
from sim_harness.verify.transports.auth import Authenticator, load_key
from sim_harness.verify.transports.codec import SerialCodec, SerialStream
from sim_harness.verify.transports.node import NodeLibrary
from sim_harness.verify.update_check import checked_run

ROOT = Path(__file__).resolve().parent.parent
CFG = load_config()
SPEC = CFG.frames
CODEC = SerialCodec(SPEC)
PITCH = CFG.axes["pitch"]


@pytest.fixture(scope="module")
def design():
    return fly_safe_design(CFG)


@pytest.fixture(scope="module")
def node():
    return NodeLibrary(SPEC, "fdi")


# -- the limits ---------------------------------------------------------------------------------

def test_the_issue_record_is_refused():
    """L_a -10 % made a healthy pitch bench isolate a mechanical fault in 17 % of
    its samples (inside the old +-50 %): outside the limits now."""
    limits = update.parameter_limits(list(PITCH.items()), CFG.required("fdi").update_limits)
    assert update.plausible(limits, dict(PITCH, L_a=0.9 * PITCH["L_a"])) == ["L_a"]
    assert update.plausible(limits, dict(PITCH, L_a=0.97 * PITCH["L_a"])) == []
    assert update.plausible(limits, dict(PITCH, L_g=1.01 * PITCH["L_g"])) == ["L_g"]


def _campaign_spreads():
    """{parameter: (lowest, highest) relative bench spread} of the mismatch campaigns' cases."""
    out = {}
    for name in ("mismatch.toml", "mismatch_envelope.toml"):
        for case in tomllib.loads((ROOT / "campaigns" / name).read_text())["case"]:
            for key, v in case.get("overrides", {}).items():
                parts = key.split(".")
                if parts[0] == "axes" and parts[2] == "bench" and parts[3] in PITCH:
                    rel = v / CFG.axes[parts[1]][parts[3]] - 1.0
                    lo, hi = out.get(parts[3], (0.0, 0.0))
                    out[parts[3]] = (min(lo, rel), max(hi, rel))
    return out


def test_limits_are_within_what_the_mismatch_campaigns_measured():
    """Every parameter the campaigns move (and a residual reads) is limited to
    the spread they showed the diagnosis tolerates (0 false alarms), mirrored:
    a record moving the model by d is the bench moving by -d."""
    spreads = _campaign_spreads()
    limits = CFG.required("fdi").update_limits
    read = ("L_a", "k_s", "d_s", "J_e", "b_e")        # k_t, J_a: no residual reads them (bench_update_limits.py)
    for n in read:
        lo, hi = spreads[n]
        assert -hi - 1e-9 <= limits[n][0] < 0 < limits[n][1] <= -lo + 1e-9, (n, limits[n], spreads[n])
    assert limits["L_a"] == (-0.03, 0.03)


def test_limits_are_relative_ranges_and_checked():
    lim = dict((n, (lo, hi)) for n, lo, hi in update.parameter_limits([("L_a", 0.15), ("b_a", -2.0)],
                                                                      {"L_a": (-0.03, 0.01), "b_a": (-0.1, 0.2)}))
    assert lim["L_a"] == pytest.approx((0.1455, 0.1515)) and lim["b_a"] == pytest.approx((-2.2, -1.6))
    raw = CFG.raw["fdi"]
    for bad, match in (({"L_a": [0.01, 0.02]}, r"update_limits.L_a: \[0.01, 0.02\]; needs -1 <= lo < 0 < hi"),
                       ({"L_a": [-0.01]}, r"update_limits.L_a: \[-0.01\]; expected \[lo, hi\]"),
                       ({"L_a": [-2.0, 0.1]}, r"needs -1 <= lo < 0 < hi")):
        with pytest.raises(ConfigError, match=match):
            parse_fdi({**raw, "update_limits": bad}, "cfg [fdi]", CFG.sample_rate_hz)
    for bad, match in (({"level": 1.0}, r"update_check.level: 1.0 must be below 1"),
                       ({"window_s": 1.0}, r"update_check"),
                       ({"probation_s": 100.0}, r"at most 60 s")):
        with pytest.raises(ConfigError, match=match):
            parse_fdi({**raw, "update_check": bad}, "cfg [fdi]", CFG.sample_rate_hz)


# -- the check on the node, against the Python mirror ----------------------------------------------

def _inputs(design, duration, overrides=None, scenario=None, seed=3):
    log = simulate(None, experiment="sine", seed=seed, duration=duration, progress=False, overrides=overrides,
                   profile_params={"amplitude_deg": 9.0}, scenario=scenario)
    return np.ascontiguousarray(firmware_inputs(design, log), np.float32)


def _node_run(node, x, records):
    """Steps on the host node with ``records`` {sample: [(axis, values)]} sent
    (serial, secured) just before that sample: (residuals, status, commit results)."""
    node.reset()
    a = Authenticator(load_key(), SPEC.mac_bytes)
    node.synchronise(a)
    seq, revision, results = 0, 1, []
    res = np.empty((x.shape[0], 10), np.float32)
    status = np.empty((x.shape[0], 4), np.uint32)
    for k in range(x.shape[0]):
        for axis, values in records.get(k, ()):
            out = b""
            for i, w in enumerate(update.record_words(axis, values, revision=revision)):
                out += node.serial_bytes(CODEC.secured("parameter", seq, struct.pack("<HI", i, w), a))
                seq += 1
            revision += 1
            (_st, f), = SerialStream(CODEC).feed(out)
            results.append(update.RESULTS[struct.unpack("<HI", f.payload)[1]])
        res[k], status[k] = node.step(x[k])

    def read(index):
        nonlocal seq
        (_st, f), = SerialStream(CODEC).feed(node.serial_bytes(
            CODEC.secured("parameter", seq, struct.pack("<HI", index, 0), a)))
        seq += 1
        return struct.unpack("<HI", f.payload)[1]
    counts = {n: read(0x4000 + k) for k, n in enumerate(update.RESULTS)}
    checks = [read(update.REG_CHECK + ax) for ax in range(2)]
    return res, status, results, counts, checks


def _same(node_out, mirror):
    res, status, results, _, _ = node_out
    m_res, m_status, records = mirror
    assert results == [r.result for r in records]
    assert res.tobytes() == m_res.tobytes()
    assert np.array_equal(status, m_status)


def test_a_plausible_record_that_alarms_is_rolled_back(design, node):
    """The bench's lever arm sits 5 % below the identified one; a record moves the
    model's 3 % above it (plausible): the pitch bank alarms in the probation and
    the node rolls the record back; node and mirror agree bit for bit."""
    x = _inputs(design, 8.0, overrides={"axes.pitch.bench.L_a": 0.95 * PITCH["L_a"]})
    records = {500: [(0, dict(PITCH, L_a=1.03 * PITCH["L_a"]))]}
    out = _node_run(node, x, records)
    mirror = checked_run(design, x, records)
    _same(out, mirror)
    (rec,) = mirror[2]
    ref_n, prob_n, _ = update.check_windows(design)
    assert rec.result == "applied" and rec.outcome == "alarm" and rec.swap == 500 + ref_n
    assert rec.swap < rec.rollback <= rec.swap + prob_n
    counts, checks = out[3], out[4]
    assert counts["rolled_back"] == 1 and counts["applied"] == 1
    assert checks[0] & 0xF == 0 and (checks[0] >> 4) & 0xF == update.CHECK_OUTCOMES.index("alarm")


def test_a_good_record_passes_another_waits_and_the_other_axis_is_independent(design, node):
    x = _inputs(design, 5.0)
    ref_n, prob_n, _ = update.check_windows(design)
    records = {400: [(0, dict(PITCH, k_s=1.1 * PITCH["k_s"]))],
               700: [(0, dict(PITCH, k_s=1.15 * PITCH["k_s"])), (1, dict(CFG.axes["yaw"], d_s=0.9 * CFG.axes["yaw"]["d_s"]))],
               400 + ref_n + prob_n: [(0, dict(PITCH, k_s=1.15 * PITCH["k_s"]))]}
    out = _node_run(node, x, records)
    mirror = checked_run(design, x, records)
    _same(out, mirror)
    assert [(r.result, r.outcome) for r in mirror[2]] == [("applied", "passed"), ("busy", None),
                                                           ("applied", "passed"), ("applied", None)]
    assert mirror[2][0].swap == 400 + ref_n and mirror[2][0].rollback is None
    assert out[3]["busy"] == 1 and out[3]["rolled_back"] == 0
    assert out[4][0] & 0xF == update.CHECK_PHASES.index("probation")      # the last one still runs


def test_a_record_is_withheld_while_the_fdi_alarms(design, node):
    """A 3 A bias on the first current sensor from 1 s: the reference window is
    not fault-free, the record is withheld (not applied, counted)."""
    scen = {"scenario": {"name": "bias", "experiment": "sine"},
            "fault": [{"axis": "pitch", "signal": "i_meas_1", "type": "bias", "magnitude": 3.0, "unit": "A",
                       "start_s": 1.0}]}
    x = _inputs(design, 4.0, scenario=scen)
    records = {2000: [(0, dict(PITCH, k_s=1.1 * PITCH["k_s"]))]}
    out = _node_run(node, x, records)
    mirror = checked_run(design, x, records)
    _same(out, mirror)
    assert [(r.result, r.outcome, r.swap) for r in mirror[2]] == [("applied", "withheld", None)]
    assert out[3]["withheld"] == 1 and (out[4][0] >> 4) & 0xF == update.CHECK_OUTCOMES.index("withheld")


def test_the_level_rule_in_c(tmp_path):
    """The end of a probation on synthetic counters (the generated update C
    compiled with a driver): a residual above its reference peak and its level
    rolls back; at the level, or below its own reference peak, it passes."""
    gen = ROOT / "generated" / "fly_safe"
    driver = tmp_path / "drive.c"
    driver.write_text(r'''
#include <stdio.h>
#include <string.h>
#include "fdi_fly_safe_update.h"
static fdi_fly_safe_t fdi;
static fdi_fly_safe_update_t u;
static uint32_t status[FDI_FLY_SAFE_N_STATUS_TOTAL];
static int run(uint16_t reference, uint16_t peak)
{
    fdi_fly_safe_update_init(&u);
    memset(&fdi, 0, sizeof fdi);
    u.check[0].phase = FDI_FLY_SAFE_CHECK_PROBATION;
    u.check[0].left = 2u;
    u.check[0].reference[FDI_FLY_SAFE_RES_R3_MA] = reference;
    u.checking = 1u;
    fdi.axis[0].count[FDI_FLY_SAFE_RES_R3_MA] = peak;
    fdi_fly_safe_update_check(&u, &fdi, status);
    fdi.axis[0].count[FDI_FLY_SAFE_RES_R3_MA] = 0u;
    fdi_fly_safe_update_check(&u, &fdi, status);
    return (int)(u.check[0].outcome * 10u + u.pending);
}
int main(void)
{
    printf("%d %d %d %d\n", run(0u, 22u), run(0u, 23u), run(25u, 25u), run(25u, 26u));
    return 0;
}
''')
    exe = tmp_path / "drive"
    subprocess.run(["gcc", "-std=c99", "-O2", "-ffp-contract=off", "-I", str(gen), "-o", str(exe), str(driver),
                    str(gen / "fdi_fly_safe.c"), str(gen / "fdi_fly_safe_update.c"), "-lm"], check=True)
    got = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()
    level = math.floor(CFG.required("fdi").update_check["level"] * 30)       # r3_MA: persistence 30
    assert level == 22
    passed, rolled = update.CHECK_OUTCOMES.index("passed") * 10, update.CHECK_OUTCOMES.index("level") * 10 + 1
    assert got == [str(passed), str(rolled), str(passed), str(rolled)]
