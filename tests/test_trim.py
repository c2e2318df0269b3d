"""Start-up offset trim ([fdi.residuals.<name>] trim = {samples, limit}): once
the init inhibit ends, the residual stays inhibited for M more samples while
its raw values are summed; then offset = clamp(sum / M, -L, +L) and the
residual reported and evaluated is r - offset. The reference computes the
clamped mean (restarting the window on an invalid input), the generated C
(float32 and q31) is bit-exact with it, a bias beyond L still fires, and bad
values exit 2 naming the key."""
import functools
from pathlib import Path

import numpy as np
import pytest

import tvcfdi.fly_safe_firmware as fw
from codegen.apps.fly_safe import fly_safe_design
from codegen.c.float32 import render
from codegen.config import ConfigError, load_config
from codegen.discrete.evaluation import INHIBITED, status_field, trim_offset
from config_edits import with_residual_option
from codegen.discrete.qformats import design_fixed
from sim_harness.sim.simulator import simulate
from sim_harness.verify.device import FirmwareLibrary
from sim_harness.verify.fixed_reference import FixedLibrary, fixed_trims, run_fixed
from sim_harness.verify.reference import firmware_inputs, run_float32, trim_limits, trim_residuals

Q31_GENERATE = functools.partial(fw.generate_fly_safe, arith="q31")

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "fly_safe.toml"
M, LIMIT = 256, 0.0005


def with_trim(text, residual, trim):
    """The configuration text with ``trim = ...`` (None: no trim line) in ``[fdi.residuals.<residual>]``."""
    return with_residual_option(text, residual, "trim", trim)


@pytest.fixture(scope="module")
def configs(tmp_path_factory):
    d = tmp_path_factory.mktemp("trim")
    out = {}
    # r3_MA at the threshold it had before the trim (0.58 mm / 50): the biases below are sized to it;
    # r2_MA and r1p_MA as before their trims (fixed 14 / 16 mrad), so that r3_MA's is the only trim
    text = CONFIG.read_text()
    text = with_residual_option(with_residual_option(text, "r3_MA", "threshold", "0.00058"), "r3_MA", "persistence", "50")
    for other, threshold in (("r2_MA", "0.014"), ("r1p_MA", "0.016")):
        text = with_residual_option(with_residual_option(with_trim(text, other, None), other, "adaptive", None),
                                    other, "threshold", threshold)
    for name, trim in (("plain", None), ("trim", f"{{ samples = {M}, limit = {LIMIT} }}")):
        out[name] = d / f"{name}.toml"
        out[name].write_text(with_trim(text, "r3_MA", trim))
    return out


@pytest.fixture(scope="module")
def designs(configs):
    return {k: fly_safe_design(load_config(p)) for k, p in configs.items()}


def col_of(design, axis, residual):
    return [(a, r) for a, _, r in design.residuals].index((axis, residual))


def test_settings_read_the_trim(configs, designs):
    lim = load_config(configs["trim"]).fdi.residuals["r3_MA"]
    assert lim.trim.samples == M and lim.trim.limit == LIMIT and lim.trim.shift == 8
    assert load_config(configs["plain"]).fdi.residuals["r3_MA"].trim is None
    assert designs["trim"].digest != designs["plain"].digest


def test_offset_is_the_clamped_mean_of_the_window(designs):
    d = designs["trim"]
    n, W = 1500, d.settings.inhibit_samples
    rng = np.random.default_rng(3)
    res = rng.normal(0, 1e-4, (n, len(d.residuals))).astype(np.float32)
    valid = np.ones((n, len(d.raw_inputs)), bool)
    for axis, bias in (("pitch", 3e-4), ("yaw", -2e-3)):      # yaw: beyond the limit
        res[:, col_of(d, axis, "r3_MA")] += np.float32(bias)
    out, window = trim_residuals(d, res, valid, trim_limits(d, np.float32))
    for axis, bias in (("pitch", 3e-4), ("yaw", -2e-3)):
        c = col_of(d, axis, "r3_MA")
        assert np.flatnonzero(window[:, c]).tolist() == list(range(W, W + M))
        total = np.float32(0)
        for v in res[W:W + M, c]:       # float32, sample by sample, as the C sums
            total = np.float32(total + v)
        mean = float(total) / M
        off = np.float32(np.clip(mean, -LIMIT, LIMIT))
        assert trim_offset(total, M, LIMIT) == off
        assert np.array_equal(out[:W + M, c], res[:W + M, c])          # raw until trimmed
        assert np.array_equal(out[W + M:, c], res[W + M:, c] - off)
        assert abs(float(off) - np.clip(bias, -LIMIT, LIMIT)) < 2e-5
    # only the trimmed residuals change
    others = [j for j in range(len(d.residuals)) if d.residuals[j][2] != "r3_MA"]
    assert np.array_equal(out[:, others], res[:, others]) and not window[:, others].any()


def test_an_invalid_input_in_the_window_restarts_it_and_one_after_keeps_the_offset(designs):
    d = designs["trim"]
    n, W = 2500, d.settings.inhibit_samples
    res = np.full((n, len(d.residuals)), 1e-3, np.float32)
    c = col_of(d, "pitch", "r3_MA")
    res[:, c] = np.linspace(0, 1e-3, n, dtype=np.float32)
    valid = np.ones((n, len(d.raw_inputs)), bool)
    ya = [(a, r) for a, r in d.raw_inputs].index(("pitch", "y_a"))
    bad = W + 100
    valid[bad, ya] = False                    # inhibits r3_MA for W samples from `bad`
    late = 2200
    valid[late, ya] = False                   # after the trim: no new window
    out, window = trim_residuals(d, res, valid, trim_limits(d, np.float32))
    start = bad + W
    assert np.flatnonzero(window[:, c]).tolist() == list(range(W, bad)) + list(range(start, start + M))
    total = np.float32(0)
    for v in res[start:start + M, c]:
        total = np.float32(total + v)
    off = trim_offset(total, M, np.float32(LIMIT))
    assert np.array_equal(out[start + M:, c], res[start + M:, c] - off)   # one offset, kept past `late`


def test_q31_offset_is_a_rounded_shift_clamped_to_the_integer_limit():
    assert trim_offset(255, 256, 1000) == 1              # (255 + 128) >> 8
    assert trim_offset(127, 256, 1000) == 0
    assert trim_offset(-129, 256, 1000) == -1            # floor((-129 + 128) / 256)
    assert trim_offset(-129, 256, 1000, "floor") == -1
    assert trim_offset(255, 256, 1000, "floor") == 0
    assert trim_offset(256 * 5000, 256, 1000) == 1000 and trim_offset(-256 * 5000, 256, 1000) == -1000
    assert trim_offset(np.float32(np.nan), 256, np.float32(1.0)) == 0.0


def fault_free_inputs(design, seed=0, duration=3.0, bias_m=0.0):
    """Sine experiment, both axes, fault-free; ``bias_m`` added to both y_a readings from the start."""
    log = simulate(experiment="sine", seed=seed, progress=False, duration=duration)
    x = firmware_inputs(design, log)
    for j, (axis, name) in enumerate(design.raw_inputs):
        if name == "y_a":
            x[:, j] += bias_m
    return x


def test_a_bias_beyond_the_limit_still_fires_one_within_is_absorbed(designs):
    """The pitch potentiometer reads 0.3 mm high (bench twin) plus an added bias."""
    d, plain = designs["trim"], designs["plain"]
    j = d.banks.index(("pitch", "mechanical"))
    c = col_of(d, "pitch", "r3_MA")
    bit = 1 << [s.name for s in d.axes[0].banks[1].sections].index("r3_MA")
    after = slice(d.settings.inhibit_samples + M, None)
    seen = {}
    for bias in (0.00015, 0.0004, 0.002):
        x = fault_free_inputs(d, bias_m=bias)
        for name, design in (("trim", d), ("plain", plain)):
            run = run_float32(design, x)
            seen[(bias, name)] = (bool((status_field(run.status[:, j], "fired") & bit).any()),
                                  float(np.mean(run.residuals[after, c])))
    # 0.45 mm in all, within the limit: absorbed (the plain residual keeps it)
    assert abs(seen[(0.00015, "trim")][1]) < 5e-5 and seen[(0.00015, "plain")][1] > 4e-4
    # 0.7 mm: the plain residual fires, the trimmed one keeps 0.2 mm, under its threshold
    assert seen[(0.0004, "plain")][0] and not seen[(0.0004, "trim")][0]
    assert abs(seen[(0.0004, "trim")][1] - 2e-4) < 5e-5
    # 2.3 mm: 1.8 mm remain beyond the 0.5 mm limit, 3 x the threshold: still fires
    assert seen[(0.002, "trim")][0] and abs(seen[(0.002, "trim")][1] - 1.8e-3) < 5e-5


def test_the_trim_window_is_inhibited_in_the_status(designs):
    d = designs["trim"]
    x = fault_free_inputs(d, duration=1.5)
    st = run_float32(d, x).status
    W = d.settings.inhibit_samples
    for axis in ("pitch", "yaw"):
        j = d.banks.index((axis, "mechanical"))
        bit = 1 << [s.name for s in d.axes[0].banks[1].sections].index("r3_MA")
        inh = (status_field(st[:, j], "inhibited") & bit) != 0
        assert np.flatnonzero(inh).tolist() == list(range(W + M))
        assert (status_field(st[W:W + M, j], "state") == INHIBITED).all()
        assert (status_field(st[W + M:, j], "state") != INHIBITED).all()


@pytest.mark.parametrize("generate", [fw.generate_fly_safe, Q31_GENERATE])
def test_c_with_a_trim_is_bit_exact(tmp_path, configs, designs, generate):
    out = tmp_path / "out"
    s = generate(configs["trim"], out, cases=[("sine + beta, y_a (Fig. 18)", "sine", "ma_beta_then_ya.toml")],
                 log=lambda m: None)
    assert all(c.bit_exact for c in s.cases)
    source = next(p for p in out.glob("fdi_*.c") if "replay" not in p.name and "update" not in p.name)
    assert "trim(c, st, " in source.read_text()
    # invalid y_a readings inside the window (restart) and after it (offset kept), through the library
    d = designs["trim"]
    x = fault_free_inputs(d, duration=2.5, bias_m=0.0004)
    ya = [k for k, (_, name) in enumerate(d.raw_inputs) if name == "y_a"]
    x[d.settings.inhibit_samples + 50, ya[0]] = np.nan
    x[2200, ya] = 1.0
    if generate is fw.generate_fly_safe:
        lib = FirmwareLibrary(next(out.glob("build/lib*.so")), d, "fdi_fly_safe")
        dev, ref = lib.run(x), run_float32(d, x)
        assert np.array_equal(dev.residuals.view(np.uint32), ref.residuals.view(np.uint32))
    else:
        fixed = design_fixed(d, load_config(configs["trim"]))
        lib = FixedLibrary(next(out.glob("build/lib*.so")), fixed, "fdi_fly_safe_q31")
        codes = fixed.codes(x)
        dev, ref = lib.run(codes), run_fixed(fixed, codes)
        assert np.array_equal(dev.residuals, ref.residuals)
        assert any(t is not None and t[1] >= 1 for t in fixed_trims(fixed))
    assert np.array_equal(dev.status, ref.status)
    assert (status_field(ref.status[:, d.banks.index(("pitch", "mechanical"))], "inhibited") != 0).sum() > \
        2 * d.settings.inhibit_samples + M - 1


def test_without_trim_the_c_has_no_trim_code(designs):
    for name, d in designs.items():
        files = render(d)
        text = "".join(v for k, v in files.items() if k.endswith((".c", ".h")))
        assert ("trim" in text) == (name == "trim")


@pytest.mark.parametrize("trim, words", [
    ("{ samples = 255, limit = 0.0005 }", ["r3_MA.trim.samples", "power of two"]),
    ("{ samples = 65536, limit = 0.0005 }", ["r3_MA.trim.samples", "[2, 32768]"]),
    ("{ samples = 1, limit = 0.0005 }", ["r3_MA.trim.samples", "[2, 32768]"]),
    ("{ samples = 256.0, limit = 0.0005 }", ["r3_MA.trim.samples", "integer"]),
    ("{ samples = 256, limit = 0.0 }", ["r3_MA.trim.limit"]),
    ("{ samples = 256, limit = -1e-3 }", ["r3_MA.trim.limit"]),
    ("{ samples = 256, limit = nan }", ["r3_MA.trim.limit", "finite"]),
    ("{ samples = 256, limit = inf }", ["r3_MA.trim.limit", "finite"]),
    ("{ samples = 256 }", ["r3_MA.trim", "both"]),
    ("{ samples = 256, limit = 0.0005, window = 3 }", ["r3_MA.trim", "unknown key"]),
    ("256", ["r3_MA.trim", "expected a table"]),
])
def test_bad_trims_name_the_key(tmp_path, capsys, trim, words):
    bad = tmp_path / "bad.toml"
    bad.write_text(with_trim(CONFIG.read_text(), "r3_MA", trim))
    with pytest.raises(ConfigError) as err:
        load_config(bad)
    assert all(w in str(err.value) for w in words), str(err.value)
    out = tmp_path / "out"
    assert fw.main(["--config", str(bad), "--out", str(out)]) == 2
    assert "Traceback" not in capsys.readouterr().err and not out.exists()


def test_campaign_metrics_skip_the_trim_window(designs):
    """0.7 mm of potentiometer bias: the raw residual over the window is above
    the threshold for 256 samples, yet the critical level (counter reset over
    inhibited samples) and the fault-free time start after it."""
    from tvcfdi.campaign.metrics import bank_views, evaluate_run
    d = designs["trim"]
    assert d.settings.settle_samples == d.settings.inhibit_samples + M
    x = fault_free_inputs(d, bias_m=0.0004)
    run = run_float32(d, x)
    c = col_of(d, "pitch", "r3_MA")
    ma = d.axes[0].banks[1]
    W, t = d.settings.inhibit_samples, ma.limits[[s.name for s in ma.sections].index("r3_MA")].threshold
    assert np.abs(run.residuals[W:W + M, c]).min() > t
    m = evaluate_run(bank_views(d), run.residuals, run.status, [], d.sample_time, d.settings.settle_samples)
    peak = next(p for p in m["peaks"] if p["axis"] == "pitch" and p["residual"] == "r3_MA")
    assert peak["critical_ratio"] < 0.6 and peak["peak_ratio"] < 1
    assert m["false_alarms"] == [] and m["inhibited_s"] == 0.0
    assert m["fault_free_s"] == pytest.approx(2 * (x.shape[0] - W - M) * d.sample_time)
