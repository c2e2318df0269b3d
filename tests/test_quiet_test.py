"""Quiet test ([fdi] quiet_fraction = q): a bank says "isolated: k" only while
every residual outside fault k's may-set is quiet (not inhibited, persistence
counter 0, |r| < q t, not fired since the bank last had nothing fired),
"detected" otherwise; the reference agrees with a
sample-by-sample model of the rule, and the generated C (float32 and q31)
with the reference, bit for bit."""
import functools
import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

import tvcfdi.fly_safe_firmware as fw
from tvcfdi.campaign.execution import design_firmware_for, run_inputs
from tvcfdi.campaign.spec import load_campaign
from codegen.config import load_config
from codegen.discrete.evaluation import DETECTED, ISOLATED, NO_FAULT, DecisionLogic, quiet_level, quiet_q31, status_field
from sim_harness.verify.reference import _validated, run_float32, threshold_traces

Q31_GENERATE = functools.partial(fw.generate_fly_safe, arith="q31")

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "fly_safe.toml"
Q = 0.5


def config_with(directory, quiet, hold=20):
    """The default configuration with ``quiet_fraction = quiet`` (None: no key) and the hold ``hold``."""
    text = re.sub(r"(?m)^quiet_fraction = .*\n", "", CONFIG.read_text())
    assert "isolation_hold_samples = 20\n" in text
    line = f"isolation_hold_samples = {hold}\n" + ("" if quiet is None else f"quiet_fraction = {quiet}\n")
    path = directory / f"q{quiet}_h{hold}.toml"
    path.write_text(text.replace("isolation_hold_samples = 20\n", line))
    return path


@pytest.fixture(scope="module")
def configs(tmp_path_factory):
    d = tmp_path_factory.mktemp("quiet")
    return {key: config_with(d, *key) for key in ((None, 20), (Q, 20), (Q, 0))}


@pytest.fixture(scope="module")
def near_threshold_run(configs):
    """A 0.75 A bias on the second current sensor (sensitivity campaign, seed
    100): r1_PS and r2_PS both hover at their thresholds."""
    case = {c.name: c for c in load_campaign(ROOT / "campaigns" / "sensitivity.toml").cases}["i_meas_2@0.75"]
    f = design_firmware_for(configs[(None, 20)], "float32", "/nonexistent")
    return run_inputs(case, 100, f, configs[(None, 20)])


def design_of(path):
    return design_firmware_for(path, "float32", "/nonexistent").design


def test_settings_read_the_quiet_fraction(configs):
    plain = load_config(configs[(None, 20)]).fdi
    quiet = load_config(configs[(Q, 20)]).fdi
    assert plain.quiet_fraction == 0.0 and "quiet_fraction" not in plain.as_dict()
    assert quiet.quiet_fraction == Q and quiet.as_dict()["quiet_fraction"] == Q
    assert design_of(configs[(None, 20)]).digest != design_of(configs[(Q, 20)]).digest


def test_doubt_mask_is_the_complement_of_the_isolated_faults_may_set():
    # fault 0: must r0, may r0 and r1 (a -1 entry); fault 1: must r2
    logic = DecisionLogic(("r0", "r1", "r2"), ("a", "b"), (0b001, 0b100), (0b011, 0b100), (True, True))
    assert logic.doubt_mask(0b001) == 0b100      # isolates a: r2 must be quiet, r1 may respond
    assert logic.doubt_mask(0b011) == 0b100
    assert logic.doubt_mask(0b100) == 0b011      # isolates b
    assert logic.doubt_mask(0b101) == 0          # isolates nothing
    assert logic.doubt_mask(0) == 0


def test_quiet_level_float32_and_q31():
    t = np.float32(0.79)
    assert quiet_level(t, 0.6) == np.float32(np.float32(0.6) * t) and quiet_level(t, 0.6).dtype == np.float32
    assert quiet_q31(0.5) == 2**30 and quiet_q31(0.999999999999) == 2**31 - 1
    ti = np.array([0, 1, 1000, 2**31 - 1], np.int64)
    assert quiet_level(ti, 0.5).tolist() == [0, 0, 500, 2**30 - 1]
    assert abs(int(quiet_level(123456789, 0.6)) - 0.6 * 123456789) <= 1


def loop_status(design, residuals, valid, thresholds):
    """The rule sample by sample (docs/c-api.md), for one axis's banks: the
    up/down counter (fast step included, against the fixed or adaptive threshold), loud, the residuals seen fired in the episode, doubt, the
    hold count; returns (state, fault) per bank."""
    s = design.settings
    q, H, M = s.quiet_fraction, s.isolation_hold, s.inhibit_samples
    out, rcol = [], 0
    ax = design.axes[0]
    nraw = len(ax.chain.raw_inputs)
    since_invalid = np.zeros(nraw, np.int64)
    inh_in = np.zeros((residuals.shape[0], nraw), bool)
    for n in range(residuals.shape[0]):
        since_invalid = np.where(~valid[n, :nraw] | (n == 0), 0, since_invalid + 1)
        inh_in[n] = since_invalid < M
    for b in ax.banks:
        states, faults, _ = b.logic.table()
        count = [0] * len(b.limits)
        trim = [lim.trim.samples if lim.trim is not None else 0 for lim in b.limits]   # start-up trim windows
        left = list(trim)
        fired, last, settle, seen = 0, 0, 0, 0
        st, fa = [], []
        for n in range(residuals.shape[0]):
            loud = inhibited = 0
            for i, (lim, dep) in enumerate(zip(b.limits, b.depends)):
                th = np.asarray(thresholds[rcol + i])
                r, t = float(residuals[n, rcol + i]), float(th if th.ndim == 0 else th[n])   # fixed or adaptive
                blocked = any(inh_in[n, j] for j in range(nraw) if dep >> j & 1)
                if left[i]:             # in the window: inhibited; an inhibited input restarts it
                    left[i] = trim[i] if blocked else left[i] - 1
                    blocked = True
                if blocked:
                    count[i], fired, inhibited, loud = 0, fired & ~(1 << i), inhibited | 1 << i, loud | 1 << i
                    continue
                if abs(r) > t:
                    fast = lim.fast is not None and abs(r) > lim.fast.ratio * t
                    count[i] = min(count[i] + (lim.fast.step if fast else 1), lim.persistence)
                    fired |= (1 << i) if count[i] == lim.persistence else 0
                else:
                    count[i] = max(count[i] - 1, 0)
                    fired &= ~(1 << i) if count[i] == 0 else ~0
                if count[i] != 0 or not abs(r) < float(quiet_level(np.float32(t), q)):
                    loud |= 1 << i
            seen = (seen | fired) if fired else 0
            doubt = b.logic.doubt_mask(fired) & (loud | seen)
            settle = 0 if (fired != last or doubt) else min(settle + 1, H)
            last = fired
            state, fault = int(states[fired]), int(faults[fired])
            if state == ISOLATED and (settle < H or doubt):
                state, fault = DETECTED, NO_FAULT
            st.append(-1 if inhibited else state)
            fa.append(fault)
        out.append((np.array(st), np.array(fa)))
        rcol += len(b.limits)
    return out


@pytest.mark.parametrize("hold", [20, 0])
def test_reference_follows_the_rule_and_only_demotes_isolations(configs, near_threshold_run, hold):
    quiet = design_of(configs[(Q, hold)])
    plain = dataclasses.replace(quiet, settings=dataclasses.replace(quiet.settings, quiet_fraction=0.0))
    x = near_threshold_run
    run = run_float32(quiet, x)
    a, b = run_float32(plain, x).status, run.status
    assert (status_field(a, "fired") == status_field(b, "fired")).all()      # counters untouched
    sa, sb = status_field(a, "state"), status_field(b, "state")
    changed = sa != sb
    assert changed[:, 0].any()                                               # pitch power stage
    assert ((sa[changed] == ISOLATED) & (sb[changed] == DETECTED)).all()
    assert (status_field(b, "multiple") == status_field(a, "multiple")).all()
    # sample by sample, pitch banks
    valid, _ = _validated(quiet, np.asarray(x, np.float32), np.float32)
    thr = threshold_traces(quiet, run.signals)
    for col, (st, fa) in enumerate(loop_status(quiet, run.residuals, valid, thr)):
        ok = st >= 0
        assert (sb[ok, col] == st[ok]).all() and (status_field(b[ok, col], "fault") == fa[ok]).all()
    # where it still says "isolated", the doubted residuals are under q t
    ps = quiet.axes[0].banks[0]
    iso = np.flatnonzero(sb[:, 0] == ISOLATED)
    for k in iso:
        doubt = ps.logic.doubt_mask(int(status_field(b[k, 0], "fired")))
        for i in range(len(ps.limits)):
            if doubt >> i & 1:
                assert abs(run.residuals[k, i]) < Q * np.broadcast_to(thr[i], (len(x),))[k] * 1.000001


@pytest.mark.parametrize("generate, hold", [(fw.generate_fly_safe, 0), (Q31_GENERATE, 20)])
def test_c_with_the_quiet_test_is_bit_exact(tmp_path, configs, generate, hold):
    s = generate(configs[(Q, hold)], tmp_path / "out", log=lambda m: None,
                 cases=[("sine + i_meas_2", "sine", "ps_second_sensor.toml"),
                        ("tour", "sine", "fault_types_tour.toml")])
    headers = "".join(p.read_text() for p in (tmp_path / "out").glob("*.h"))
    assert "_QUIET_FRACTION" in headers
    assert all(c.bit_exact for c in s.cases)


@pytest.mark.parametrize("value, message", [
    ("-0.1", "must be in \\[0, 1\\)"), ("1.0", "must be in \\[0, 1\\)"), ('"half"', "is not a number"),
    ("true", "is not a number"), ("nan", "finite"),
])
def test_bad_quiet_fraction_exits_2_naming_it(tmp_path, capsys, configs, value, message):
    bad = tmp_path / "bad.toml"
    bad.write_text(configs[(Q, 20)].read_text().replace(f"quiet_fraction = {Q}\n", f"quiet_fraction = {value}\n"))
    out = tmp_path / "out"
    assert fw.main(["--config", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and re.search(r"\[fdi\]\.quiet_fraction: .*" + message, err), err
    assert not out.exists()
