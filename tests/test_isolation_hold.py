"""Isolation hold ([fdi] isolation_hold_samples): a bank says "isolated" only
once its fired pattern has held H samples, "detected" before; the C does the
same as the float32 reference, bit for bit, in float32 and q31."""
import functools
from pathlib import Path

import numpy as np
import pytest

import tvcfdi.fly_safe_firmware as fw
from codegen.apps.fly_safe import fly_safe_design
from codegen.config import ConfigError, load_config
from codegen.discrete.evaluation import DETECTED, ISOLATED, status_field
from sim_harness.verify.reference import firmware_inputs, run_float32
from sim_harness.sim.simulator import simulate

Q31_GENERATE = functools.partial(fw.generate_fly_safe, arith="q31")

ROOT = Path(__file__).resolve().parent.parent
HOLD = 35


def config_with_hold(directory, hold):
    text = (ROOT / "configs" / "fly_safe.toml").read_text()
    assert "isolation_hold_samples = 20\n" in text          # the default configuration's hold
    path = directory / f"hold{hold}.toml"
    path.write_text(text.replace("isolation_hold_samples = 20\n", f"isolation_hold_samples = {hold}\n"))
    return path


@pytest.fixture(scope="module")
def hold_config(tmp_path_factory):
    return config_with_hold(tmp_path_factory.mktemp("hold"), HOLD)


@pytest.fixture(scope="module")
def no_hold_config(tmp_path_factory):
    return config_with_hold(tmp_path_factory.mktemp("nohold"), 0)


def test_hold_turns_early_isolations_into_detections(hold_config, no_hold_config):
    held = fly_safe_design(load_config(hold_config))
    plain = fly_safe_design(load_config(no_hold_config))
    assert plain.settings.isolation_hold == 0 and held.settings.isolation_hold == HOLD
    log = simulate(experiment="sine", scenario=ROOT / "scenarios/ps_second_sensor.toml", seed=3, duration=14.0,
                   progress=False)
    x = firmware_inputs(plain, log)
    a, b = run_float32(plain, x).status, run_float32(held, x).status
    assert (status_field(a, "fired") == status_field(b, "fired")).all()      # the counters are untouched
    sa, sb = status_field(a, "state"), status_field(b, "state")
    changed = sa != sb
    assert changed.any()
    assert ((sa[changed] == ISOLATED) & (sb[changed] == DETECTED)).all()
    for col in range(b.shape[1]):
        fired = status_field(b[:, col], "fired").astype(np.int64)
        for k in np.flatnonzero(sb[:, col] == ISOLATED):
            assert (fired[max(0, k - HOLD):k + 1] == fired[k]).all()       # held for H samples before


@pytest.mark.parametrize("generate", [fw.generate_fly_safe, Q31_GENERATE])
def test_c_with_a_hold_is_bit_exact(tmp_path, hold_config, generate):
    s = generate(hold_config, tmp_path / "out", cases=[("sine + f1_PS, f2_PS", "sine", "ps_unit_then_sensor1.toml")],
                 log=lambda m: None)
    headers = "".join(p.read_text() for p in (tmp_path / "out").glob("*.h"))
    assert f"_ISOLATION_HOLD {HOLD}u" in headers
    assert all(c.bit_exact for c in s.cases)


def test_bad_hold_names_the_key(tmp_path, hold_config):
    bad = tmp_path / "bad.toml"
    bad.write_text(hold_config.read_text().replace(f"isolation_hold_samples = {HOLD}", "isolation_hold_samples = -3"))
    with pytest.raises(ConfigError, match=r"\[fdi\].isolation_hold_samples: -3"):
        load_config(bad)
