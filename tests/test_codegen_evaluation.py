"""Residual evaluation settings, decision logic, signal chain alignment,
design digest and the emitter's number formatting."""
import copy
import dataclasses
import tomllib
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from codegen.apps.fly_safe import fly_safe_banks
from codegen.c.float32 import c_float, c_identifier, render
from codegen.config import ConfigError, load_config
from codegen.config.fdi import parse_fdi
from codegen.discrete.design import design_firmware
from codegen.discrete.evaluation import (DETECTED, HEALTHY, ISOLATED, NO_FAULT, NOT_ISOLABLE, decision_logic,
                                         pack_status, status_field)
from codegen.fdi.analysis import decision_table

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "fly_safe.toml"


@lru_cache(maxsize=None)
def default():
    cfg = load_config()
    banks = fly_safe_banks(cfg)
    return cfg, banks, design_firmware(cfg, banks=banks)


def write_config(tmp_path, edit):
    """A copy of the default configuration with ``edit(text) -> text`` applied."""
    path = tmp_path / "bench.toml"
    path.write_text(edit(CONFIG.read_text()))
    return path


def test_classify_agrees_with_the_decision_table_for_every_pattern():
    _, banks, _ = default()
    for bank in banks["pitch"].values():
        table = decision_table(bank)
        logic = decision_logic(table)
        n = len(table.residuals)
        for p in range(1 << n):
            fired = [(p >> i) & 1 for i in range(n)]
            state, fault = logic.classify(p)
            expect = table.isolate(fired)
            if p == 0:
                assert (state, fault) == (HEALTHY, NO_FAULT)
            elif expect is not None:
                assert state == ISOLATED and table.faults[fault] == expect
            else:
                assert state in (DETECTED, NOT_ISOLABLE) and fault == NO_FAULT


def test_mechanical_bank_patterns():
    """Table 2: two residuals identify one fault; one residual alone is still
    developing; all three is more than one fault."""
    _, banks, _ = default()
    logic = decision_logic(decision_table(banks["pitch"]["mechanical"]))
    r2, r3, r1p = 1, 2, 4
    assert logic.classify(r2 | r3) == (ISOLATED, logic.faults.index("theta"))
    assert logic.classify(r2 | r1p) == (ISOLATED, 1)
    assert logic.classify(r2) == (DETECTED, NO_FAULT)
    assert logic.classify(r2 | r3 | r1p) == (NOT_ISOLABLE, NO_FAULT)


def test_multiple_fault_flag():
    """Power stage: r1_PS and r2_PS together are a fault of the second sensor,
    or f1_PS and f2_PS at once (Fig. 16 after 20 s): the flag says so. In
    Table 2 two faults always fire all three residuals, no single-fault row."""
    _, banks, _ = default()
    ps = decision_logic(decision_table(banks["pitch"]["power_stage"]))
    both = 0b11
    assert ps.classify(both) == (ISOLATED, ps.faults.index("i_meas_2"))
    assert ps.multiple(both) == 1 and ps.multiple(0b01) == 0 and ps.multiple(0b10) == 0
    ma = decision_logic(decision_table(banks["pitch"]["mechanical"]))
    assert [ma.multiple(p) for p in range(8)] == [0, 0, 0, 0, 0, 0, 0, 1]
    w = pack_status(ISOLATED, 1, both, 0, 0, 1)
    assert int(status_field(w, "multiple")) == 1 and int(status_field(w, "state")) == ISOLATED


def test_status_word_round_trip():
    w = pack_status(np.array([2, 4]), np.array([1, 15]), np.array([5, 0]), np.array([0, 9]), np.array([0, 3]))
    assert list(status_field(w, "state")) == [2, 4]
    assert list(status_field(w, "fault")) == [1, 15]
    assert list(status_field(w, "fired")) == [5, 0]
    assert list(status_field(w, "invalid")) == [0, 9]
    assert list(status_field(w, "inhibited")) == [0, 3]


def test_alignment_routes_every_input_of_a_prefiltered_residual_through_the_prefilter():
    _, _, design = default()
    chain = design.axes[0].chain
    assert chain.routes["r3_MA"] == ("theta_lp", "y_a_lp")
    # r1p_MA and r2_MA read beta: their other inputs also pass the IMU's dynamics
    # ([fdi.sensor_dynamics], tests/test_sensor_dynamics.py), and beta is read through the gimbal's
    # input map ([fdi.input_maps], tests/test_input_maps.py)
    assert chain.routes["r1p_MA"] == ("beta_map_lp", "y_a_lp_as_beta")
    assert chain.routes["r2_MA"] == ("theta_as_beta", "beta_map")  # no analog input: no prefilter
    assert chain.routes["r1_PS"] == ("i_meas_2_lp", "i_ref_lp")
    roles = {d.name: d.role for d in chain.derived}
    assert roles["theta_lp"] == roles["beta_map_lp"] == "alignment"
    assert roles["beta_map"] == "map"
    assert "theta_dot_f" not in roles      # a model output no residual of the default banks reads
    lp = [d.section for d in chain.derived if d.name.endswith("_lp")]
    assert all(s.b == lp[0].b and s.a == lp[0].a for s in lp)  # one and the same H(z)


def test_a_derived_signal_only_an_adaptive_threshold_reads_is_computed(tmp_path):
    from config_edits import with_residual_option
    path = write_config(tmp_path, lambda t: with_residual_option(
        t, "r3_MA", "adaptive", '{ signal = "theta_dot_f", gain = 1e-6, lowpass_hz = 10 }'))
    cfg = load_config(path)
    chain = design_firmware(cfg, banks=fly_safe_banks(cfg)).axes[0].chain
    roles = {d.name: d.role for d in chain.derived}
    assert roles["theta_dot_f"] == "model" and "theta_dot_f" not in {s for r in chain.routes.values() for s in r}


def test_bank_dependencies_cover_the_raw_inputs_of_each_route():
    _, _, design = default()
    ax = design.axes[0]
    raw = ax.chain.raw_inputs
    mech = ax.banks[1]
    dep = dict(zip([s.name for s in mech.sections], mech.depends))
    assert dep["r3_MA"] == (1 << raw.index("theta")) | (1 << raw.index("y_a"))
    assert dep["r1p_MA"] == (1 << raw.index("beta")) | (1 << raw.index("y_a"))


def test_digest_follows_parameters_and_settings():
    cfg, banks, design = default()
    assert design_firmware(cfg, banks=banks).digest == design.digest
    settings = cfg.fdi
    changed = dataclasses.replace(settings, inhibit_samples=settings.inhibit_samples + 1)
    assert design_firmware(cfg, banks=banks, settings=changed).digest != design.digest
    raw = copy.deepcopy(cfg.raw)
    raw["fdi"]["residuals"]["r2_MA"]["threshold"] *= 2
    cfg2 = dataclasses.replace(cfg, fdi=parse_fdi(raw["fdi"], "cfg [fdi]", cfg.sample_rate_hz))
    assert design_firmware(cfg2, banks=banks).digest != design.digest


@pytest.mark.parametrize("edit, message", [
    (lambda t: t[:t.index("[fdi]")], "missing table \\[fdi\\]"),
    (lambda t: t.replace("threshold = 0.29", "threshold = -0.29"), "must be a finite positive number"),
    (lambda t: t.replace("persistence = 50", "persistence = 0", 1), "integer in"),
    (lambda t: t.replace('method = "tustin"', 'method = "euler"'), "choose one of"),
    (lambda t: t.replace("y_a = [-0.04, 0.04]", "y_a = [0.04, -0.04]"), "not below"),
    (lambda t: t.replace("inhibit_samples = 300", "inhibit_samples = 300.5"), "integer"),
])
def test_bad_fdi_tables_are_refused_with_the_field_named(tmp_path, edit, message):
    path = write_config(tmp_path, edit)
    with pytest.raises(ConfigError, match=message):
        design_firmware(load_config(path), banks=default()[1])


def test_missing_residual_limits_are_refused(tmp_path):
    path = write_config(tmp_path, lambda t: t.replace("[fdi.residuals.r3_MA]\n", "[fdi.residuals.r3_MAX]\n"))
    cfg = load_config(path)
    _, banks, _ = default()
    with pytest.raises(ConfigError, match="r3_MA"):
        design_firmware(cfg, banks=banks)


@pytest.mark.parametrize("x", [0.0, -0.0, 1.0, 1e-30, 3.4e38, -2.1e-3, 1 / 3, 1.94244885, 9.05814304e-05])
def test_c_float_round_trips_float32(x):
    text = c_float(x)
    assert text.endswith("f") and ("." in text or "e" in text)
    assert np.float32(float(text[:-1])) == np.float32(x)
    assert str(np.float32(float(text[:-1]))) == str(np.float32(x))  # sign of zero kept


def test_c_identifier():
    assert c_identifier("beta (f2_MA)") == "beta_f2_MA"
    assert c_identifier("2x") == "_2x"


def test_render_is_deterministic_and_carries_the_digest():
    _, _, design = default()
    a, b = render(design), render(design)
    assert a == b
    assert design.digest in a["fdi_fly_safe.h"]
    assert "fdi_fly_safe_pitch_power_stage_step" in a["fdi_fly_safe.h"]
    tomllib.loads(CONFIG.read_text())  # the configuration stays valid TOML
