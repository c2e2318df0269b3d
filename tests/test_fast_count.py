"""Fast count ([fdi.residuals.<name>] fast = {ratio, step}): a sample with
|r| > ratio * t steps the persistence counter by `step` instead of 1, so a
large fault fires in ceil(N / step) samples while a residual hovering near
its threshold still needs N net samples. The reference follows the rule, the
generated C (float32 and q31) is bit-exact with it, the campaign's critical
level is the counter's, and bad values exit 2 naming the key."""
import functools
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

import tvcfdi.fly_safe_firmware as fw
from tvcfdi.campaign.metrics import critical_level
from config_edits import assert_config_refused, with_residual_option
from codegen.config import load_config
from codegen.config.fdi import FastCount
from sim_harness.verify.reference import _persistence, firmware_inputs, run_float32
from sim_harness.sim.simulator import simulate
from codegen.apps.fly_safe import fly_safe_design
from codegen.discrete.evaluation import status_field

Q31_GENERATE = functools.partial(fw.generate_fly_safe, arith="q31")

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "fly_safe.toml"


def with_fast(text, residual, fast):
    """The configuration text with ``fast = ...`` (None: no fast line) in ``[fdi.residuals.<residual>]``."""
    return with_residual_option(text, residual, "fast", fast)


@pytest.fixture(scope="module")
def fast_config(tmp_path_factory):
    text = CONFIG.read_text()
    for r in ("r1_PS", "r2_PS", "r2_MA"):
        text = with_fast(text, r, "{ ratio = 2, step = 4 }")
    path = tmp_path_factory.mktemp("fast") / "fast.toml"
    path.write_text(text)
    return path


def counter(over, strong, step, N):
    """The rule, sample by sample: (counter, fired) after each sample."""
    c, f, out = 0, False, []
    for o, s in zip(over, strong):
        c = min(c + (step if s else 1), N) if o else max(c - 1, 0)
        f = (f or c == N) and c > 0
        out.append((c, f))
    return out


def test_a_large_exceedance_fires_in_n_over_step_samples_a_small_one_in_n():
    N, step = 50, 4
    none = np.zeros(200, bool)
    big = np.ones(200, bool)
    fired_big, _ = _persistence(big, none, N, big, step)
    fired_small, _ = _persistence(big, none, N, none, step)
    assert np.argmax(fired_big) == math.ceil(N / step) - 1
    assert np.argmax(fired_small) == N - 1
    # release: one per sample under the threshold, whatever the step that got there
    over = np.r_[np.ones(20, bool), np.zeros(100, bool)]
    fired, _ = _persistence(over, np.zeros(120, bool), N, over, step)
    assert fired[19] and fired[19 + N - 1] and not fired[19 + N]


@settings(max_examples=80, deadline=None)
@given(st.lists(st.integers(0, 2), min_size=1, max_size=150), st.integers(2, 20), st.integers(2, 6))
def test_reference_counter_is_the_rule(levels, N, step):
    step = min(step, N)
    lv = np.array(levels)
    over, strong = lv >= 1, lv >= 2
    fired, counting = _persistence(over, np.zeros(lv.size, bool), N, strong, step)
    assert fired.tolist() == [f for _, f in counter(over, strong, step, N)]
    assert counting.tolist() == [c > 0 for c, _ in counter(over, strong, step, N)]


def counter_fires(a, reset, t, N, fast):
    c = 0
    for x, r in zip(a, reset):
        if r:
            c = 0
            continue
        c = min(c + (min(fast.step, N) if x > fast.ratio * t else 1), N) if x > t else max(c - 1, 0)
        if c == N:
            return True
    return False


@settings(max_examples=60, deadline=None)
# no float64 subnormals: there x / ratio * ratio != x (the fast-count candidate level loses bits);
# the residuals the campaigns measure are float32, which are never subnormal as float64
@given(st.lists(st.floats(0, 10, allow_nan=False, allow_subnormal=False), min_size=1, max_size=120),
       st.integers(2, 12), st.sampled_from([2, 4]), st.integers(2, 8), st.integers(0, 2**31))
@example(values=[0.0, 0.0, 1.0, 1.0, 0.0, 1.0, 1.0], N=11, ratio=2, step=5, seed=1_580_604_263)  # a reset
def test_critical_level_is_the_fast_counters(values, N, ratio, step, seed):
    a = np.array(values)
    reset = np.random.default_rng(seed).random(a.size) < 0.1
    fast = FastCount(ratio, step)
    L = critical_level(a, reset, N, fast)
    assert not counter_fires(a, reset, L, N, fast)
    if L > 0:
        assert counter_fires(a, reset, np.nextafter(L, -1.0), N, fast)
    assert L >= critical_level(a, reset, N)      # a fast count can only fire earlier


def test_fast_count_shortens_the_delay_of_a_large_fault(fast_config, tmp_path):
    """Fig. 16's 3 A fault fires r1_PS sooner than without the power stage's fast counts."""
    plain_config = tmp_path / "plain.toml"
    plain_config.write_text(with_fast(with_fast(CONFIG.read_text(), "r1_PS", None), "r2_PS", None))
    fast, plain = fly_safe_design(load_config(fast_config)), fly_safe_design(load_config(plain_config))
    assert plain.settings.residuals["r1_PS"].fast is None and fast.settings.residuals["r1_PS"].fast is not None
    log = simulate(experiment="sine", seed=5, progress=False, axes=["pitch"], duration=12.0,
                   scenario=ROOT / "scenarios" / "ps_unit_then_sensor1.toml")
    x = firmware_inputs(plain, log)
    j = plain.banks.index(("pitch", "power_stage"))
    fired = {name: status_field(run_float32(d, x).status[:, j], "fired") for name, d in
             (("fast", fast), ("plain", plain))}
    first = {k: int(np.argmax(v != 0)) for k, v in fired.items()}
    assert fired["plain"].any() and first["fast"] < first["plain"]


@pytest.mark.parametrize("generate", [fw.generate_fly_safe, Q31_GENERATE])
def test_c_with_fast_counts_is_bit_exact(tmp_path, fast_config, generate):
    s = generate(fast_config, tmp_path / "out", cases=[("sine + f1_PS, f2_PS (Fig. 16)", "sine",
                                                        "ps_unit_then_sensor1.toml"),
                                                       ("sine + beta, y_a (Fig. 18)", "sine", "ma_beta_then_ya.toml")],
                 log=lambda m: None)
    source = next(p for p in (tmp_path / "out").glob("fdi_*.c") if "replay" not in p.name and "update" not in p.name)
    assert "fast_step(" in source.read_text()
    assert all(c.bit_exact for c in s.cases)


@pytest.mark.parametrize("fast, words", [
    ("{ ratio = 3, step = 4 }", ["r1_PS.fast.ratio", "power of two"]),
    ("{ ratio = 2, step = 1 }", ["r1_PS.fast.step"]),
    ("{ ratio = 2, step = 51 }", ["r1_PS.fast.step", "[2, 50]"]),
    ("{ ratio = 2 }", ["r1_PS.fast", "both"]),
    ("{ ratio = 2, step = 4, level = 1 }", ["r1_PS.fast", "unknown key"]),
    ("3", ["r1_PS.fast", "expected a table"]),
])
def test_bad_fast_counts_name_the_key(tmp_path, capsys, fast, words):
    assert_config_refused(tmp_path, capsys, with_fast(CONFIG.read_text(), "r1_PS", fast), words)
