"""Adaptive thresholds ([fdi.residuals.<name>] adaptive = {signal, gain,
lowpass_hz}): t[n] = t0 + g m[n], m the one-pole low-pass of |signal|. The
float32 reference follows the formula, the q31 model agrees with it, the
generated C (float32 and q31) is bit-exact with both, bad keys exit 2 naming
the key, and the campaign metrics and the thresholds tool use the trace."""
import functools
import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import lfilter

import tvcfdi.fly_safe_firmware as fw
from codegen.apps.fly_safe import fly_safe_design
from tvcfdi.campaign.metrics import BankView, evaluate_run
from tvcfdi.campaign.spec import ThresholdRule
from tvcfdi.campaign.thresholds import design_thresholds, write_config
from codegen.config import load_config
from codegen.discrete.evaluation import HEALTHY, NO_FAULT, pack_status, status_field
from codegen.discrete.qformats import design_fixed
from sim_harness.sim.simulator import simulate
from sim_harness.verify.fixed_reference import fixed_threshold_traces, run_fixed
from sim_harness.verify.reference import firmware_inputs, run_float32, threshold_traces

Q31_GENERATE = functools.partial(fw.generate_fly_safe, arith="q31")

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "fly_safe.toml"
FLOOR, GAIN, FC = 0.0015, 4.0e-4, 10.0   # a low floor: the fixed one alone would fire on motion


def with_r2_ma(text, body):
    """The configuration text with the [fdi.residuals.r2_MA] table's body replaced."""
    new, n = re.subn(r"^\[fdi\.residuals\.r2_MA\]\n(?:[^\[\n].*\n)*", f"[fdi.residuals.r2_MA]\n{body}\n",
                     text, count=1, flags=re.M)
    assert n == 1
    return new


def adaptive_body(floor=FLOOR, **adaptive):
    ad = {"signal": '"theta_dot_f"', "gain": GAIN, "lowpass_hz": FC} | adaptive
    inner = ", ".join(f"{k} = {v}" for k, v in ad.items())
    return f"threshold = {floor}\npersistence = 50\nadaptive = {{ {inner} }}"


@pytest.fixture(scope="module")
def configs(tmp_path_factory):
    d = tmp_path_factory.mktemp("adaptive")
    text = re.sub(r"^adaptive = \{ share = .*\n", "", CONFIG.read_text(), flags=re.M)  # r1p_MA: its own floor
    adaptive, fixed = d / "adaptive.toml", d / "fixed.toml"
    adaptive.write_text(with_r2_ma(text, adaptive_body()))
    fixed.write_text(with_r2_ma(text, f"threshold = {FLOOR}\npersistence = 50"))
    return adaptive, fixed


@pytest.fixture(scope="module")
def step_run(configs):
    adaptive, fixed = configs
    da, df = fly_safe_design(load_config(adaptive)), fly_safe_design(load_config(fixed))
    log = simulate(experiment="step", seed=3, progress=False, axes=["pitch", "yaw"],
                   profile_params={"amplitudes_deg": [8.0, 9.0]})
    x = firmware_inputs(da, log)
    return da, df, x, run_float32(da, x), run_float32(df, x)


def test_settings_read_the_adaptive_table(configs):
    lim = load_config(configs[0]).fdi.residuals["r2_MA"]
    assert (lim.threshold, lim.adaptive.signal, lim.adaptive.gain, lim.adaptive.lowpass_hz) == \
        (FLOOR, "theta_dot_f", GAIN, FC)
    b, a = lim.adaptive.coefficients(1e-3)
    assert a == pytest.approx(math.exp(-2 * math.pi * FC * 1e-3)) and b == pytest.approx(GAIN * (1 - a))
    assert load_config(configs[1]).fdi.residuals["r2_MA"].adaptive is None


def test_reference_threshold_is_the_floor_plus_the_filtered_magnitude(step_run):
    da, df, x, ra, rf = step_run
    col = da.residuals.index(("pitch", "mechanical", "r2_MA"))
    sig = np.abs(ra.signals[:, da.signals.index(("pitch", "theta_dot_f"))].astype(float))
    t32 = threshold_traces(da, ra.signals)[col]
    t64 = threshold_traces(da, ra.signals, np.float64)[col]
    b, a = da.settings.residuals["r2_MA"].adaptive.coefficients(da.sample_time)
    expect = FLOOR + lfilter([b], [1.0, -a], sig)
    assert t32.dtype == np.float32 and np.allclose(t32, expect, rtol=1e-5, atol=1e-9)
    assert np.allclose(t64, expect, rtol=1e-12)
    assert t32.max() > 2 * FLOOR                   # the steps move the threshold
    limits = [lim for ax in da.axes for b in ax.banks for lim in b.limits]
    assert all((np.ndim(t) == 0) == (lim.adaptive is None)      # a trace exactly where one is configured
               for t, lim in zip(threshold_traces(da, ra.signals), limits))
    # |r| > t counts against the trace: a higher threshold can only fire less
    bit = 1 << 0                                   # r2_MA, bit 0 of the mechanical bank
    j = da.banks.index(("pitch", "mechanical"))
    fired_a = status_field(ra.status[:, j], "fired") & bit
    fired_f = status_field(rf.status[:, j], "fired") & bit
    assert fired_f.any() and (fired_a != fired_f).any()
    assert not (fired_a & ~fired_f).any()


def test_q31_threshold_trace_agrees_with_the_float_one(configs, step_run):
    da, _, x, ra, _ = step_run
    config = load_config(configs[0])
    fixed = design_fixed(da, config)
    run = run_fixed(fixed, fixed.codes(x))
    col = da.residuals.index(("pitch", "mechanical", "r2_MA"))
    tq = fixed_threshold_traces(fixed, run.signals)[col] * fixed.residual_scales()[col]   # pitch: the first axis
    t64 = threshold_traces(da, run_float32(da, fixed.dequantised(fixed.codes(x))).signals, np.float64)[col]
    assert np.abs(tq - t64).max() < 5e-7        # rad: the q31 trace's rounding, 0.03 % of the floor


@pytest.mark.parametrize("generate", [fw.generate_fly_safe, Q31_GENERATE])
def test_c_with_an_adaptive_threshold_is_bit_exact(tmp_path, configs, generate):
    s = generate(configs[0], tmp_path / "out", cases=[("step", "step", None),
                                                      ("sine + beta, y_a (Fig. 18)", "sine", "ma_beta_then_ya.toml")],
                 log=lambda m: None)
    source = next(p for p in (tmp_path / "out").glob("fdi_*.c") if "replay" not in p.name and "update" not in p.name)
    assert "adaptive threshold, low-pass of |theta_dot_f|" in source.read_text()
    assert all(c.bit_exact for c in s.cases)


BAD = [
    (adaptive_body(gain=0.0), r"r2_MA\.adaptive\.gain"),
    (adaptive_body(gain=-1e-4), r"r2_MA\.adaptive\.gain"),
    (adaptive_body(gain='"big"'), r"r2_MA\.adaptive\.gain"),
    (adaptive_body(lowpass_hz=500.0), r"r2_MA\.adaptive\.lowpass_hz.*Nyquist"),
    (adaptive_body(lowpass_hz=0), r"r2_MA\.adaptive\.lowpass_hz"),
    (adaptive_body(signal=3), r"r2_MA\.adaptive\.signal"),
    (adaptive_body(signal='"nope"'), r"r2_MA\.adaptive\.signal: 'nope' is not a signal of the chain"),
    (adaptive_body(speed=1), r"r2_MA\.adaptive: unknown key\(s\) \['speed'\]"),
    ("threshold = 0.01\npersistence = 50\nadaptive = { signal = \"beta\", gain = 1.0 }",
     r"r2_MA\.adaptive: missing \['lowpass_hz'\]"),
    ("threshold = 0.01\npersistence = 50\nadaptive = 2.0", r"r2_MA\.adaptive: expected a table"),
    ("threshold = 0.01\npersistence = 50\nadaptiv = 2.0", r"r2_MA: unknown key\(s\) \['adaptiv'\]"),
]


@pytest.mark.parametrize("body, message", BAD)
def test_bad_adaptive_key_exits_2_naming_it(tmp_path, capsys, body, message):
    bad = tmp_path / "bad.toml"
    bad.write_text(with_r2_ma(CONFIG.read_text(), body))
    out = tmp_path / "out"
    assert fw.main(["--config", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and re.search(message, err), err
    assert not out.exists()


def test_metrics_count_against_the_threshold_trace():
    n, dt = 3000, 1e-3
    bank = BankView("pitch", "mechanical", 0, (0, 1, 2), ("r2_MA", "r3_MA", "r1p_MA"), (1.0, 1.0, 1.0),
                    (20, 20, 20), ("theta", "beta (f2_MA)", "y_a (f3_MA)"))
    res = np.zeros((n, 3))
    res[1000:2000, 0] = 1.5                 # above the floor 1 ...
    trace = np.ones(n)
    trace[900:2100] = 2.0                   # ... under the adaptive threshold
    status = pack_status(np.full((n, 1), HEALTHY), NO_FAULT, 0, 0, 0)
    fixed = evaluate_run([bank], res, status, [], dt, 300, candidates={"r2_MA": (20,)})
    adapt = evaluate_run([bank], res, status, [], dt, 300, candidates={"r2_MA": (20,)},
                         thresholds=[trace, 1.0, 1.0])
    peak = {m: next(p for p in r["peaks"] if p["residual"] == "r2_MA") for m, r in (("f", fixed), ("a", adapt))}
    assert peak["f"]["critical_ratio"] == pytest.approx(1.5) and peak["a"]["critical_ratio"] == pytest.approx(0.75)
    assert peak["a"]["peak_ratio"] == pytest.approx(0.75)
    level = next(lv["level"] for lv in adapt["levels"] if lv["residual"] == "r2_MA")
    assert level == pytest.approx(0.75)     # lambda x floor: the scaled trace just does not fire


def test_thresholds_tool_scales_floor_and_gain_together(tmp_path, configs):
    rows = [{"ok": True, "fault_free_s": 10.0,
             "levels": [{"residual": "r2_MA", "persistence": 50, "level": 0.006}],
             "peaks": [{"residual": "r2_MA", "peak_ratio": 0.9}]}]
    rule = ThresholdRule(margin=1.25, persistence=None, tolerance=0.1)
    designed = design_thresholds(rows, rule, {"r2_MA": FLOOR}, {"r2_MA": (GAIN, 0.0)})
    thr, pers, detail = designed["r2_MA"]
    assert (thr, pers) == (pytest.approx(0.0075), 50)
    assert detail["gain"] == pytest.approx(GAIN * 0.0075 / FLOOR) and "rate_gain" not in detail
    out = tmp_path / "trained.toml"

    class Campaign:
        name, path, seeds = "train", tmp_path / "c.toml", [1000]

    write_config(configs[0], out, designed, Campaign, 1.25)
    lim = load_config(out).fdi.residuals["r2_MA"]
    assert lim.threshold == pytest.approx(0.0075) and lim.adaptive.gain == pytest.approx(detail["gain"])
    assert (lim.adaptive.signal, lim.adaptive.lowpass_hz) == ("theta_dot_f", FC)
