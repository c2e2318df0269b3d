"""Noise test ([fdi.residuals.<name>] noise = {level, window}): the mean
square of a residual's sample-to-sample change over about `window` samples,
v = (v - v/W) + d^2/W; a sample with v > level^2 counts as over the
threshold. Its statistic converges to the change's variance, the integer
(q31) statistic tracks the exact one, a noise fault fires the residuals of
its row while the fault-free run fires nothing, the generated C (float32 and
q31) is bit-exact with the references, the threshold tool designs its level,
and bad values exit 2 naming the key."""
import functools
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

import tvcfdi.fly_safe_firmware as fw
from codegen.apps.fly_safe import fly_safe_design
from codegen.c.float32 import render
from tvcfdi.campaign.metrics import rms_change
from tvcfdi.campaign.spec import CampaignError, ThresholdRule, load_campaign
from tvcfdi.campaign.thresholds import design_thresholds, write_config
from config_edits import assert_config_refused, with_residual_option
from codegen.config import load_config
from codegen.config.fdi import NoiseTest
from codegen.discrete.evaluation import HEALTHY, ISOLATED, NOISE_CLIP, noise_level, noise_statistic, status_field
from sim_harness.sim.simulator import simulate
from sim_harness.verify.reference import firmware_inputs, run_float32

Q31_GENERATE = functools.partial(fw.generate_fly_safe, arith="q31")

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "fly_safe.toml"
SCENARIO = ROOT / "scenarios" / "noise_faults.toml"


def with_noise(text, residual, noise):
    """The configuration text with ``noise = ...`` (None: no noise line) in ``[fdi.residuals.<residual>]``."""
    return with_residual_option(text, residual, "noise", noise)


def without_noise(text):
    for name in load_config(CONFIG).fdi.residuals:
        text = with_noise(text, name, None)
    return text


def test_settings_read_the_noise_test():
    lim = load_config(CONFIG).fdi.residuals
    tests = {name: l.noise for name, l in lim.items() if l.noise is not None}
    assert tests, "the default configuration has noise tests"
    for t in tests.values():
        assert isinstance(t, NoiseTest) and t.level > 0 and 2 ** t.shift == t.window


def test_statistic_converges_to_the_variance_of_the_change():
    """White noise of variance s^2: d = r_n - r_{n-1} has variance 2 s^2, and so does v."""
    s, W = 0.3, 256
    r = np.random.default_rng(3).normal(0.0, s, 40 * W).astype(np.float32) + np.float32(5.0)  # an offset is not noise
    level = noise_level(0.3)              # clip 16 x 0.09: |d| > 2.8 sd, 0.5 % of the changes
    v = noise_statistic(r, np.arange(r.size) < 10, 8, level)
    assert v.dtype == np.float32 and v[0] == 0
    assert abs(float(v[10 * W:].mean()) / (2 * s * s) - 1) < 0.05
    assert np.allclose(np.sqrt(v[100:].astype(float)), rms_change(r, np.arange(r.size) < 10, W, 0.3)[100:],
                       rtol=1e-4, atol=1e-6)


def test_one_step_of_the_residual_is_not_noise():
    """A bias that appears (or clears) moves v by at most NOISE_CLIP w^2 / W, not by its square."""
    r = np.zeros(3000, np.float32)
    r[1000:] = 100.0
    v = noise_statistic(r, np.zeros(r.size, bool), 10, noise_level(0.01))
    assert float(v.max()) == pytest.approx(NOISE_CLIP * 1e-4 / 1024, rel=1e-5) and v.max() < noise_level(0.01)


def test_integer_statistic_tracks_the_exact_one():
    """q31: (v - (v >> k)) + (d^2 >> k) on the exact square stays within 1e-6 (relative) of the real recursion, the clip included."""
    k = 6
    r = np.random.default_rng(4).integers(-2**30, 2**30, 3000).astype(np.int32)
    r[1000:1100] = 2**31 - 1          # saturated stretch: d^2 still below 2^64
    r[1100] = -2**31
    level = 2**59                     # clip 2^63: the saturated swing (2^32 - 1)^2 is clipped
    v = noise_statistic(r, np.zeros(r.size, bool), k, level)
    assert v.dtype == np.uint64
    exact, p, e = 0.0, 0, []
    for x, got in zip(r.tolist(), v.tolist()):
        exact = exact * (1 - 2.0**-k) + min((x - p) ** 2, NOISE_CLIP * level) * 2.0**-k
        p = x
        e.append(abs(got - exact) / max(exact, 1.0))
    assert max(e) < 1e-6


def test_inhibited_samples_clear_the_statistic():
    r = np.random.default_rng(5).normal(0, 1, 500).astype(np.float32)
    inh = np.zeros(500, bool)
    inh[200:210] = True
    v = noise_statistic(r, inh, 4, noise_level(1.0))
    assert (v[200:210] == 0).all() and v[199] > 0 and v[210] > 0


@pytest.fixture(scope="module")
def noise_run():
    """The default design on the noise-fault scenario (pitch moving): status words per bank."""
    design = fly_safe_design(load_config(CONFIG))
    log = simulate(experiment="sine", seed=11, progress=False, axes=["pitch", "yaw"], duration=31.0,
                   scenario=SCENARIO)
    return design, run_float32(design, firmware_inputs(design, log)).status


def test_a_noise_fault_fires_its_rows_residuals_and_nothing_before(noise_run):
    design, status = noise_run
    fired = {bank: status_field(status[:, j], "fired") for j, bank in enumerate(design.banks)}
    before = slice(1000, 6000)
    assert all((f[before] == 0).all() for f in fired.values())
    ps, ma = fired[("pitch", "power_stage")], fired[("pitch", "mechanical")]
    assert (ps[7000:10000] != 0).mean() > 0.9           # sigma 0.5 A on i_meas_1 (6-10 s)
    assert (ma[13000:16000] != 0).mean() > 0.9          # 0.5 deg on beta (12-16 s)
    assert (fired[("yaw", "power_stage")] == 0).all() and (fired[("yaw", "mechanical")] == 0).all()
    logic = {b.name: b.logic for b in design.axes[0].banks}
    # the patterns seen fit the rows of the noisy signals (the decision table holds for noise):
    # i_meas_1's whole row; within beta's may-set (r1p_MA has no noise test: "detected")
    for mask, bank, row, whole in ((ps[7000:10000], "power_stage", "i_meas_1", True),
                                   (ma[13000:16000], "mechanical", "beta", False)):
        k = next(i for i, f in enumerate(logic[bank].faults) if f.startswith(row))
        top = int(np.bincount(mask[mask != 0].astype(np.int64)).argmax())
        assert top & ~logic[bank].may[k] == 0
        assert top & logic[bank].must[k] == logic[bank].must[k] if whole else top != 0


def test_noise_the_other_residual_nearly_counts_is_not_a_confident_wrong_verdict(noise_run):
    """Noise on i_meas_2 (row: r1_PS and r2_PS) that r2_PS counts first must not read "isolated: i_meas_1"."""
    design, status = noise_run
    j = design.banks.index(("pitch", "power_stage"))
    logic = design.axes[0].banks[0].logic
    wrong = next(k for k, f in enumerate(logic.faults) if f.startswith("i_meas_1"))
    seg = slice(25000, 30000)
    state, fault = status_field(status[seg, j], "state"), status_field(status[seg, j], "fault")
    assert (state != HEALTHY).mean() > 0.5                # detected
    assert not ((state == ISOLATED) & (fault == wrong)).any()


def test_without_noise_keys_the_c_has_no_noise_test(tmp_path):
    cfg = tmp_path / "plain.toml"
    cfg.write_text(without_noise(CONFIG.read_text()))
    config = load_config(cfg)
    assert all(l.noise is None for l in config.fdi.residuals.values())
    files = render(fly_safe_design(config))
    assert not any("noise" in text for name, text in files.items() if name.endswith((".c", ".h")))


@pytest.mark.parametrize("generate", [fw.generate_fly_safe, Q31_GENERATE])
def test_c_with_noise_tests_is_bit_exact(tmp_path, generate):
    s = generate(CONFIG, tmp_path / "out", cases=[("noise faults", "sine", SCENARIO.name),
                                                  ("sine + beta, y_a (Fig. 18)", "sine", "ma_beta_then_ya.toml")],
                 log=lambda m: None)
    source = next(p for p in (tmp_path / "out").glob("fdi_*.c") if "replay" not in p.name and "update" not in p.name)
    assert "noise_test(" in source.read_text()
    assert all(c.bit_exact for c in s.cases)


def test_threshold_tool_designs_the_level(tmp_path):
    rows = [{"ok": True, "fault_free_s": 10.0, "levels": [{"residual": "r2_MA", "persistence": 30, "level": 0.01}],
             "peaks": [{"residual": "r2_MA", "peak_ratio": 0.5, "critical_ratio": 0.7, "noise_rms": 0.0011}]},
            {"ok": True, "fault_free_s": 10.0, "levels": [{"residual": "r2_MA", "persistence": 30, "level": 0.008}],
             "peaks": [{"residual": "r2_MA", "peak_ratio": 0.4, "critical_ratio": 0.6, "noise_rms": 0.0014}]}]
    rule = ThresholdRule(margin=1.25, persistence={"*": (30,)}, tolerance=0.1)
    designed = design_thresholds(rows, rule, {"r2_MA": 0.014}, noise={"r2_MA"})
    assert designed["r2_MA"][2]["noise_level"] == pytest.approx(0.0018)   # round_up(1.25 x 0.0014, 2 digits)
    assert "noise_level" not in design_thresholds(rows, rule, {"r2_MA": 0.014})["r2_MA"][2]
    wide = ThresholdRule(margin=1.25, persistence={"*": (30,)}, tolerance=0.1, noise_margin={"*": 1.25, "r2_MA": 2.0})
    assert design_thresholds(rows, wide, {"r2_MA": 0.014}, noise={"r2_MA"})["r2_MA"][2]["noise_level"] == \
        pytest.approx(0.0028)

    class Campaign:
        name, path, seeds = "probe", "probe.toml", [1, 2]
    out = tmp_path / "trained.toml"
    write_config(CONFIG, out, designed, Campaign, 1.25)
    assert load_config(out).fdi.residuals["r2_MA"].noise.level == pytest.approx(0.0018)


@pytest.mark.parametrize("noise, words", [
    ("{ level = 0.01, window = 1000 }", ["r2_MA.noise.window", "power of two"]),
    ("{ level = 0.01, window = 1 }", ["r2_MA.noise.window"]),
    ("{ level = -0.01, window = 1024 }", ["r2_MA.noise.level", "positive"]),
    ("{ level = 0.01 }", ["r2_MA.noise", "both"]),
    ("{ level = 0.01, window = 1024, gain = 2 }", ["r2_MA.noise", "unknown key"]),
    ('"loud"', ["r2_MA.noise", "expected a table"]),
])
def test_bad_noise_tests_name_the_key(tmp_path, capsys, noise, words):
    assert_config_refused(tmp_path, capsys, with_noise(CONFIG.read_text(), "r2_MA", noise), words)


def test_q31_level_is_the_square_in_integer_units():
    assert noise_level(0.5, 2.0**-10) == 2**18 and noise_level(0.5) == np.float32(0.25)


@pytest.mark.parametrize("value, key", [("0.9", "thresholds.noise_margin"), ("{ r2_MA = 0.5 }", "thresholds.noise_margin.r2_MA"),
                                        ('"wide"', "thresholds.noise_margin")])
def test_bad_noise_margin_names_the_key(value, key):
    text = (ROOT / "campaigns" / "train_thresholds.toml").read_text()
    text = re.sub(r"^noise_margin = .*$", f"noise_margin = {value}", text, flags=re.M)
    with pytest.raises(CampaignError) as err:
        load_campaign(tomllib.loads(text))
    assert key in str(err.value)
