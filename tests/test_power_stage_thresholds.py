"""The default power-stage limits (configs/fly_safe.toml, [fdi.residuals.r1_PS] and
r2_PS): t_n = t + 0.15 lowpass_100Hz(|s|), s = i_ref_lp (r1_PS) and i_meas_1_lp
(r2_PS), with fast = {ratio 2, step 4}.

Fault-free, both residuals carry the second sensor's 10 % gain error times the
current, and a step experiment's current transients (~22 A) push them to
3.6 t / 2.9 t of fixed thresholds: the same fast count on fixed thresholds fires
there, the adaptive threshold rises with the demand and does not. A 3 A
power-unit fault at low current (Fig. 16) is counted fast: detected in <= 20 ms
(the robust-diagnosis goal; 52 ms with the fixed thresholds and no fast count)."""
import re
from pathlib import Path

import numpy as np
import pytest

from codegen.apps.fly_safe import fly_safe_design
from tvcfdi.campaign.metrics import critical_level
from codegen.config import load_config
from codegen.discrete.evaluation import ISOLATED, status_field
from sim_harness.sim.simulator import simulate
from sim_harness.verify.reference import firmware_inputs, run_float32, threshold_traces

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "fly_safe.toml"


def without_adaptive(text, fixed):
    """The configuration text with the power stage's adaptive lines removed and the fixed
    thresholds ``fixed`` ({residual: t}) instead of the floors (the fast counts kept)."""
    for name, t in fixed.items():
        head = re.search(rf"^\[fdi\.residuals\.{name}\]\n", text, re.M)
        end = head.end() + re.search(r"^\[|\Z", text[head.end():], re.M).start()
        body = re.sub(r"^adaptive\s*=.*\n", "", text[head.end():end], flags=re.M)
        body, n = re.subn(r"^threshold\s*=.*$", f"threshold = {t}", body, count=1, flags=re.M)
        assert n == 1
        text = text[:head.end()] + body + text[end:]
    return text


@pytest.fixture(scope="module")
def designs(tmp_path_factory):
    fixed = tmp_path_factory.mktemp("ps") / "fixed_fast.toml"
    fixed.write_text(without_adaptive(CONFIG.read_text(), {"r1_PS": 0.79, "r2_PS": 0.78}))   # the former ones
    default, fixed = fly_safe_design(load_config()), fly_safe_design(load_config(fixed))
    for name, signal in (("r1_PS", "i_ref_lp"), ("r2_PS", "i_meas_1_lp")):
        lim = default.settings.residuals[name]
        assert lim.adaptive is not None and lim.adaptive.signal == signal and lim.fast is not None
        assert fixed.settings.residuals[name].adaptive is None and fixed.settings.residuals[name].fast == lim.fast
    return default, fixed


def ps_columns(design, axis):
    return [design.residuals.index((axis, "power_stage", r)) for r in ("r1_PS", "r2_PS")]


def test_step_transients_lift_the_threshold_instead_of_firing(designs):
    default, fixed = designs
    log = simulate(experiment="step", seed=7, progress=False, axes=["pitch", "yaw"],
                   profile_params={"amplitudes_deg": [8.5, 9.0, 8.5, 9.0]})
    x = firmware_inputs(default, log)
    run, run_fixed = run_float32(default, x), run_float32(fixed, x)
    thresholds = threshold_traces(default, run.signals)
    M = default.settings.inhibit_samples
    reset = np.arange(x.shape[0]) < M
    for axis in ("pitch", "yaw"):
        j = default.banks.index((axis, "power_stage"))
        assert not status_field(run.status[M:, j], "fired").any()
        assert status_field(run_fixed.status[M:, j], "fired").any()     # what the adaptive term prevents
        for c, name in zip(ps_columns(default, axis), ("r1_PS", "r2_PS")):
            lim = default.settings.residuals[name]
            t = thresholds[c]
            assert np.ndim(t) == 1 and t.max() > 3 * lim.threshold           # the transients move it
            ratio = np.abs(run.residuals[:, c].astype(float)) / t
            assert critical_level(ratio, reset, lim.persistence, lim.fast) < 0.9
            fixed_ratio = np.abs(run.residuals[M:, c].astype(float)) / fixed.settings.residuals[name].threshold
            assert fixed_ratio.max() > 2.5                                     # far over the fast level 2 t


@pytest.mark.filterwarnings("ignore:.*never injected")
def test_a_3_A_power_unit_fault_is_detected_within_20_ms_and_isolated(designs):
    default, _ = designs
    log = simulate(experiment="sine", seed=5, progress=False, axes=["pitch"], duration=11.0,
                   scenario=ROOT / "scenarios" / "ps_unit_then_sensor1.toml")    # f1_PS 3 A at 10 s
    run = run_float32(default, firmware_inputs(default, log))
    j = default.banks.index(("pitch", "power_stage"))
    fired = status_field(run.status[:, j], "fired")
    onset, M = 10000, default.settings.inhibit_samples
    assert not fired[M:onset].any()
    first = int(np.argmax(fired != 0))
    assert onset < first <= onset + 20
    bank = default.axes[0].banks[0]
    assert bank.name == "power_stage"
    k = next(i for i, f in enumerate(bank.logic.faults) if "f1_PS" in f)
    state, fault = status_field(run.status[:, j], "state"), status_field(run.status[:, j], "fault")
    isolated = np.flatnonzero((state == ISOLATED) & (fault == k))
    assert isolated.size and isolated[0] <= onset + 50
    # and it stays isolated: r2_PS, whose threshold follows the measured current (the power-unit
    # fault moves the current away from the demand), stays quiet
    assert (state[isolated[0]:] == ISOLATED).mean() > 0.99
