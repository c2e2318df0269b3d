"""The adaptive threshold's rate term and shared terms:

* ``adaptive = {signal, gain, lowpass_hz, rate_signal, rate_gain}``:
  ``t = t0 + lowpass(g |s| + g_r |s'[n] - s'[n-1]| / T)``, for a sensor-lag
  spread whose error follows the rate;
* ``adaptive = {share = "<residual>", scale = k}``: ``t = t0 + k u_j``, the
  term of another residual of the bank (one filter for two residuals).

The float32 reference follows the formulas, the q31 model agrees with it,
the generated C (float32 and q31) is bit-exact with both, bad keys exit 2
naming the key, and the thresholds tool scales every gain with its floor."""
import functools
import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import lfilter

import tvcfdi.fly_safe_firmware as fw
from codegen.apps.fly_safe import fly_safe_design
from tvcfdi.campaign.spec import ThresholdRule
from tvcfdi.campaign.thresholds import design_thresholds, write_config
from codegen.config import load_config
from codegen.discrete.qformats import QShare, design_fixed
from sim_harness.sim.simulator import simulate
from sim_harness.verify.fixed_reference import fixed_threshold_traces, run_fixed
from sim_harness.verify.reference import firmware_inputs, run_float32, threshold_traces

Q31_GENERATE = functools.partial(fw.generate_fly_safe, arith="q31")

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "fly_safe.toml"
FLOOR, GAIN, RATE_GAIN, FC, SCALE = 0.002, 0.03, 1.0e-4, 10.0, 0.8
RATE = f'signal = "beta_map", gain = {GAIN}, lowpass_hz = {FC}, rate_signal = "theta_as_beta", rate_gain = {RATE_GAIN}'
SHARE = f'share = "r2_MA", scale = {SCALE}'


def with_residual(text, name, body):
    """The configuration text with the [fdi.residuals.<name>] table's body replaced."""
    new, n = re.subn(rf"^\[fdi\.residuals\.{name}\]\n(?:[^\[\n].*\n)*", f"[fdi.residuals.{name}]\n{body}\n",
                     text, count=1, flags=re.M)
    assert n == 1
    return new


def body(adaptive, floor=FLOOR):
    return f"threshold = {floor}\npersistence = 30\nadaptive = {{ {adaptive} }}"


def configured(r2_ma=RATE, r1p_ma=SHARE):
    return with_residual(with_residual(CONFIG.read_text(), "r2_MA", body(r2_ma)), "r1p_MA", body(r1p_ma, 0.003))


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    path = tmp_path_factory.mktemp("rate") / "rate.toml"
    path.write_text(configured())
    return path


@pytest.fixture(scope="module")
def step_run(config):
    design = fly_safe_design(load_config(config))
    log = simulate(experiment="step", seed=5, progress=False, axes=["pitch", "yaw"],
                   profile_params={"amplitudes_deg": [8.0, 9.0]})
    x = firmware_inputs(design, log)
    return design, x, run_float32(design, x)


def test_settings_read_the_rate_term_and_the_shared_term(config):
    res = load_config(config).fdi.residuals
    ad, sh = res["r2_MA"].adaptive, res["r1p_MA"].adaptive
    assert (ad.signals, ad.rate_gain) == (("beta_map", "theta_as_beta"), RATE_GAIN)
    p = math.exp(-2 * math.pi * FC * 1e-3)
    assert ad.rate_coefficient(1e-3) == pytest.approx(RATE_GAIN * (1 - p) / 1e-3)
    assert (sh.share, sh.scale) == ("r2_MA", SCALE)
    assert ad.as_dict() == {"signal": "beta_map", "gain": GAIN, "lowpass_hz": FC, "rate_signal": "theta_as_beta",
                            "rate_gain": RATE_GAIN}


def test_reference_traces_follow_the_formulas(step_run):
    design, _, run = step_run
    col = {n: design.residuals.index(("pitch", "mechanical", n)) for n in ("r2_MA", "r1p_MA")}
    sig = run.signals.astype(float)
    s = sig[:, design.signals.index(("pitch", "beta_map"))]
    r = sig[:, design.signals.index(("pitch", "theta_as_beta"))]
    step = np.abs(np.diff(r, prepend=0.0)) / design.sample_time
    p = math.exp(-2 * math.pi * FC * design.sample_time)
    term = lfilter([1 - p], [1.0, -p], GAIN * np.abs(s) + RATE_GAIN * step)
    t32 = threshold_traces(design, run.signals)
    t64 = threshold_traces(design, run.signals, np.float64)
    assert t32[col["r2_MA"]].dtype == np.float32
    assert np.allclose(t64[col["r2_MA"]], FLOOR + term, rtol=1e-9, atol=1e-12)
    assert np.allclose(t32[col["r2_MA"]], FLOOR + term, rtol=1e-5, atol=1e-8)
    assert np.allclose(t64[col["r1p_MA"]], 0.003 + SCALE * term, rtol=1e-9, atol=1e-12)
    # the rate term is what lifts the threshold on the slews, where |beta| alone is small
    slew = step > 0.2 * step.max()
    assert (RATE_GAIN * step[slew]).mean() > (GAIN * np.abs(s[slew])).mean() * 0.1
    assert t32[col["r2_MA"]].max() > 2 * FLOOR


def test_q31_traces_agree_with_the_float_ones(config, step_run):
    design, x, _ = step_run
    fixed = design_fixed(design, load_config(config))
    assert any(isinstance(q, QShare) for q in fixed.axes[0].adaptive)
    run = run_fixed(fixed, fixed.codes(x))
    t64 = threshold_traces(design, run_float32(design, fixed.dequantised(fixed.codes(x))).signals, np.float64)
    tq = fixed_threshold_traces(fixed, run.signals)
    for n in ("r2_MA", "r1p_MA"):
        col = design.residuals.index(("pitch", "mechanical", n))
        assert np.abs(tq[col] * fixed.residual_scales()[col] - t64[col]).max() < 5e-7   # rad


@pytest.mark.parametrize("generate", [fw.generate_fly_safe, Q31_GENERATE])
def test_c_with_rate_and_shared_terms_is_bit_exact(tmp_path, config, generate):
    s = generate(config, tmp_path / "out", cases=[("step", "step", None),
                                                  ("sine + beta, y_a (Fig. 18)", "sine", "ma_beta_then_ya.toml")],
                 log=lambda m: None)
    source = next(p for p in (tmp_path / "out").glob("fdi_*.c") if "replay" not in p.name and "update" not in p.name)
    text = source.read_text()
    assert "rate of theta_as_beta" in text and f"{SCALE:g} x the term of r2_MA" in text
    assert all(c.bit_exact for c in s.cases)


BAD = [
    (body('signal = "beta_map", gain = 0.03, lowpass_hz = 10.0, rate_signal = "theta_as_beta"'),
     r"r2_MA\.adaptive: rate_signal without rate_gain"),
    (body('signal = "beta_map", gain = 0.03, lowpass_hz = 10.0, rate_gain = 1e-4'),
     r"r2_MA\.adaptive: rate_gain without rate_signal"),
    (body('signal = "beta_map", gain = 0.03, lowpass_hz = 10.0, rate_signal = "nope", rate_gain = 1e-4'),
     r"r2_MA\.adaptive\.rate_signal: 'nope' is not a signal of the chain"),
    (body('signal = "beta_map", gain = 0.03, lowpass_hz = 10.0, rate_signal = "theta_as_beta", rate_gain = -1'),
     r"r2_MA\.adaptive\.rate_gain"),
    (body('share = "r1p_MA"'), r"r2_MA\.adaptive: share without scale"),
    (body('share = "r1p_MA", scale = 0'), r"r2_MA\.adaptive\.scale"),
    (body('share = "r1p_MA", scale = 1.0, gain = 2'), r"r2_MA\.adaptive: unknown key\(s\) \['gain'\]"),
    (body('share = "r1_PS", scale = 1.0'), r"r2_MA\.adaptive\.share: 'r1_PS' is not a residual of the same bank"),
    (body('share = "r3_MA", scale = 1.0'), r"r2_MA\.adaptive\.share: 'r3_MA' is not a residual of the same bank "
                                           r"with its own adaptive term"),
]


@pytest.mark.parametrize("r2_body, message", BAD)
def test_bad_rate_or_share_key_exits_2_naming_it(tmp_path, capsys, r2_body, message):
    bad = tmp_path / "bad.toml"
    bad.write_text(with_residual(CONFIG.read_text(), "r2_MA", r2_body))
    out = tmp_path / "out"
    assert fw.main(["--config", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and re.search(message, err), err
    assert not out.exists()


def test_a_shared_term_must_not_share_a_shared_one(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(with_residual(configured(), "r3_MA", body('share = "r1p_MA", scale = 1.0')))
    assert fw.main(["--config", str(bad), "--out", str(tmp_path / "out")]) == 2
    assert re.search(r"r3_MA\.adaptive\.share: 'r1p_MA' is not a residual of the same bank with its own",
                     capsys.readouterr().err)


def test_thresholds_tool_scales_rate_gain_and_share(tmp_path, config):
    rows = [{"ok": True, "fault_free_s": 10.0,
             "levels": [{"residual": "r2_MA", "persistence": 30, "level": 0.004},
                        {"residual": "r1p_MA", "persistence": 30, "level": 0.0012}],
             "peaks": [{"residual": "r2_MA", "peak_ratio": 0.9}, {"residual": "r1p_MA", "peak_ratio": 0.9}]}]
    rule = ThresholdRule(margin=1.25, persistence=None, tolerance=0.1)
    designed = design_thresholds(rows, rule, {"r2_MA": FLOOR, "r1p_MA": 0.003}, {"r2_MA": (GAIN, RATE_GAIN)},
                                 shares={"r1p_MA": ("r2_MA", SCALE)})
    lam = {"r2_MA": 0.005 / FLOOR, "r1p_MA": 0.0015 / 0.003}
    d2, d1 = designed["r2_MA"][2], designed["r1p_MA"][2]
    assert designed["r2_MA"][0] == pytest.approx(0.005) and designed["r1p_MA"][0] == pytest.approx(0.0015)
    assert d2["gain"] == pytest.approx(GAIN * lam["r2_MA"]) and d2["rate_gain"] == pytest.approx(RATE_GAIN * lam["r2_MA"])
    assert d1["scale"] == pytest.approx(SCALE * lam["r1p_MA"] / lam["r2_MA"])
    out = tmp_path / "trained.toml"

    class Campaign:
        name, path, seeds = "train", tmp_path / "c.toml", [1000]

    write_config(config, out, designed, Campaign, 1.25)
    res = load_config(out).fdi.residuals
    ad, sh = res["r2_MA"].adaptive, res["r1p_MA"].adaptive
    assert (ad.gain, ad.rate_gain, ad.signal, ad.rate_signal) == (
        pytest.approx(d2["gain"]), pytest.approx(d2["rate_gain"]), "beta_map", "theta_as_beta")
    assert (sh.share, sh.scale) == ("r2_MA", pytest.approx(d1["scale"]))
    # the whole trace of r1p_MA scales by its own factor: floor and k u_j
    assert res["r1p_MA"].threshold + sh.scale * ad.gain == pytest.approx(lam["r1p_MA"] * (0.003 + SCALE * GAIN), rel=2e-3)
