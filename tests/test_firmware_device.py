"""The generated C on the host: bit-exact against the float32 reference on
simulated runs, accurate against float64, decoupling after discretisation
(fault-free quiet, Section 6.3 faults fire Table 2), prefilter alignment,
invalid inputs, a sanitizer build through the Makefile, and the Teensy
sketch compiled for the Cortex-M7 against stand-in headers."""
import shutil
import subprocess
from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

import sim_harness as sh
from codegen.apps.fly_safe import fly_safe_banks, sketch_files
from codegen.c.build_rules import ACCURACY_LIMIT
from codegen.c.build import build_host
from codegen.c.common import write
from codegen.c.build_rules import FLAGS
from codegen.c.float32 import render
from codegen.config import load_config
from codegen.discrete.design import design_firmware
from codegen.discrete.evaluation import DETECTED, INHIBITED, ISOLATED, status_field
from codegen.discrete.signal_chain import SENSOR_ALIGNMENT
from sim_harness.verify.device import DeviceError, FirmwareLibrary
from sim_harness.verify.equivalence import SCENARIOS, compare
from sim_harness.verify.reference import firmware_inputs, run_float32, run_float64

STUBS = Path(__file__).resolve().parent / "stubs"
ARM = shutil.which("arm-none-eabi-gcc") and shutil.which("arm-none-eabi-g++")
DURATION = 25.0  # s of the sine: the Section 6.3 faults start at 10 s and 20 s


@lru_cache(maxsize=None)
def banks():
    cfg = load_config()
    return cfg, fly_safe_banks(cfg)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    cfg, b = banks()
    design = design_firmware(cfg, banks=b)
    src = write(render(design, app_files=sketch_files), tmp_path_factory.mktemp("fdi"))
    return design, src, FirmwareLibrary(build_host(src, "fdi_fly_safe"), design)


@lru_cache(maxsize=None)
def run_log(experiment, scenario=None, seed=0, duration=DURATION, overrides=None):
    return sh.simulate(experiment=experiment, scenario=(SCENARIOS / scenario) if scenario else None, seed=seed,
                       duration=duration, progress=False, overrides=dict(overrides) if overrides else None)


def fired_share(design, status, axis, bank, t0, t1):
    """Per residual of the bank, the share of samples in [t0, t1) s where it fired."""
    j = design.banks.index((axis, bank))
    n0, n1 = int(t0 / design.sample_time), int(t1 / design.sample_time)
    fired = status_field(status[n0:n1, j], "fired")
    nres = len(next(b for a in design.axes for b in a.banks if a.name == axis and b.name == bank).sections)
    return [float(((fired >> i) & 1).mean()) for i in range(nres)]


@pytest.mark.parametrize("scenario", [None, "ps_unit_then_sensor1.toml", "ps_second_sensor.toml",
                                      "ma_beta_then_ya.toml", "ma_theta_4rev.toml"])
def test_c_is_bit_identical_to_the_float32_reference(built, scenario):
    design, _, lib = built
    x = firmware_inputs(design, run_log("sine", scenario))
    res = compare(design, lib, x, scenario or "fault-free")
    assert res.residuals_equal and res.status_equal and res.signals_equal, res.first_mismatch
    assert res.worst < ACCURACY_LIMIT


def test_float32_error_is_far_below_the_thresholds(built):
    """The 1 % budget is met with a wide margin (measured ~0.02 %); the
    comparison itself must see a nonzero float32 error, or it compares nothing."""
    design, _, lib = built
    x = firmware_inputs(design, run_log("step", duration=30.0))
    r32 = lib.run(x).residuals.astype(float)
    r64 = run_float64(design, x).residuals
    thr = np.array([design.threshold(a, r) for a, _, r in design.residuals])
    ratio = np.abs(r32 - r64).max(axis=0) / thr
    assert ratio.max() < 0.1 * ACCURACY_LIMIT
    assert ratio.max() > 0


@pytest.mark.parametrize("experiment", ["step", "sine", "mission"])
def test_fault_free_runs_stay_healthy_on_a_fresh_seed(built, experiment):
    """Thresholds were calibrated on seeds 0-2; seed 11 is new data."""
    design, _, lib = built
    status = lib.run(firmware_inputs(design, run_log(experiment, seed=11, duration=None))).status
    warm = design.settings.inhibit_samples
    assert (status_field(status[:warm], "state") == INHIBITED).all()
    assert (status_field(status[warm:], "fired") == 0).all()
    # healthy once every start-up trim window (r3_MA: 256 samples) has passed too
    assert (status_field(status[design.settings.settle_samples:], "state") == 0).all()


# (scenario, bank, window s, residuals expected to fire (Table 2), isolated fault or None)
TABLE2 = [
    ("ps_unit_then_sensor1.toml", "power_stage", (10.5, 19.9), [1, 0], "f1_PS"),
    ("ps_unit_then_sensor1.toml", "power_stage", (20.5, 25.0), [1, 1], "i_meas_2"),  # two faults: see docs
    ("ps_second_sensor.toml", "power_stage", (10.5, 25.0), [1, 1], "i_meas_2"),
    ("ma_beta_then_ya.toml", "mechanical", (10.5, 19.9), [1, 0, 1], "beta (f2_MA)"),
    ("ma_beta_then_ya.toml", "mechanical", (20.5, 25.0), [1, 1, 1], None),
    ("ma_theta_4rev.toml", "mechanical", (10.5, 25.0), [1, 1, 0], "theta"),
]


@pytest.mark.parametrize("scenario, bank, window, expect, fault", TABLE2)
def test_section_6_3_faults_fire_the_residuals_of_table_2(built, scenario, bank, window, expect, fault):
    design, _, lib = built
    status = lib.run(firmware_inputs(design, run_log("sine", scenario))).status
    share = fired_share(design, status, "pitch", bank, *window)
    assert [s > 0.99 for s in share] == [bool(e) for e in expect]
    assert all(s < 0.01 for s, e in zip(share, expect) if not e)
    j = design.banks.index(("pitch", bank))
    n0, n1 = (int(t / design.sample_time) for t in window)
    state, idx = status_field(status[n0:n1, j], "state"), status_field(status[n0:n1, j], "fault")
    logic = design.axes[0].banks[[b.name for b in design.axes[0].banks].index(bank)].logic
    if fault is None:
        assert (state == 3).mean() > 0.99
    else:
        # the quiet test ([fdi] quiet_fraction) says "detected" for ~30 ms whenever a residual
        # outside the fault's row nears q t (beta 2 deg: r3_MA touches 0.6 t, 97 % isolated)
        iso = state == ISOLATED
        assert iso.mean() > 0.95 and (idx[iso] == logic.faults.index(fault)).all()
        assert ((state == ISOLATED) | (state == DETECTED)).all()
    other = design.banks.index(("pitch", "mechanical" if bank == "power_stage" else "power_stage"))
    assert (status_field(status[300:, other], "fired") == 0).all()


def test_faults_before_onset_do_not_fire(built):
    design, _, lib = built
    for scenario in ("ps_unit_then_sensor1.toml", "ma_beta_then_ya.toml", "ma_theta_4rev.toml"):
        status = lib.run(firmware_inputs(design, run_log("sine", scenario))).status
        n = int(10.0 / design.sample_time)
        assert (status_field(status[300:n], "fired") == 0).all(), scenario


def _rms_std(design, x, residual):
    j = [f"{a}.{r}" for a, _, r in design.residuals].index(residual)
    r = run_float64(design, x).residuals[design.settings.inhibit_samples:, j]
    return float(np.std(r))


def without_sensor_dynamics(settings):
    """``settings`` without sensor dynamics: an adaptive rate term on an
    alignment copy (``theta_as_beta``) reads its source (``theta``) instead."""
    def prompt(lim):
        ad = lim.adaptive
        if getattr(ad, "rate_signal", None) and SENSOR_ALIGNMENT in ad.rate_signal:
            return replace(lim, adaptive=replace(ad, rate_signal=ad.rate_signal.split(SENSOR_ALIGNMENT)[0]))
        return lim
    return replace(settings, sensor_dynamics={},
                   residuals={name: prompt(lim) for name, lim in settings.residuals.items()})


def test_prefilter_alignment_matters():
    """Feeding theta through the same 50 Hz biquad as the potentiometer
    removes the spurious lag term of r3_MA = y_a - L_g theta (fault-free
    spread 5x smaller); for r1p_MA it is seen with an ideal IMU (a prompt
    beta, so no sensor dynamics in the design either; docs/codegen.md)."""
    cfg, b = banks()
    aligned = design_firmware(cfg, banks=b)
    aligned = design_firmware(cfg, banks=b, settings=without_sensor_dynamics(aligned.settings))
    raw = design_firmware(cfg, banks=b, settings=replace(aligned.settings, align_prefilters=False))
    x = firmware_inputs(aligned, run_log("sine", duration=30.0))
    assert _rms_std(aligned, x, "pitch.r3_MA") * 3 < _rms_std(raw, x, "pitch.r3_MA")
    ideal = (("sensors.imu.lag_s", 0.0), ("sensors.imu.latency_s", 0.0), ("sensors.imu.rate_hz", 1000.0))
    xi = firmware_inputs(aligned, run_log("sine", duration=30.0, overrides=ideal))
    assert _rms_std(aligned, xi, "pitch.r1p_MA") * 1.5 < _rms_std(raw, xi, "pitch.r1p_MA")


def test_sensor_dynamics_matter_on_the_bench():
    """With the bench IMU (lag, latency, 100 Hz hold), the residuals that read
    beta spread less when their other inputs pass the IMU's dynamics: the
    default design against the same design without them (sine, 30 s)."""
    cfg, b = banks()
    lagged = design_firmware(cfg, banks=b)
    assert lagged.settings.sensor_dynamics
    prompt = design_firmware(cfg, banks=b, settings=without_sensor_dynamics(lagged.settings))
    x = firmware_inputs(lagged, run_log("sine", duration=30.0))
    for res in ("pitch.r2_MA", "pitch.r1p_MA"):
        assert _rms_std(lagged, x, res) * 1.2 < _rms_std(prompt, x, res), res


def corrupted_inputs(design, n=6000):
    """Fault-free sine inputs with NaN, +-Inf and out-of-range stretches on
    pitch theta, beta and i_meas_1 (samples 1000-1049, 2000, 3000-3009)."""
    x = firmware_inputs(design, run_log("sine", duration=n * design.sample_time)).copy()
    col = {f"{a}.{r}": j for j, (a, r) in enumerate(design.raw_inputs)}
    x[1000:1050, col["pitch.theta"]] = np.nan
    x[2000, col["pitch.beta"]] = np.inf
    x[3000:3010, col["pitch.i_meas_1"]] = 1e6
    x[3005, col["yaw.y_a"]] = -np.inf
    return x, col


def test_invalid_inputs_are_flagged_held_and_recovered(built):
    design, _, lib = built
    x, col = corrupted_inputs(design)
    dev = lib.run(x)
    ref = run_float32(design, x)
    assert np.array_equal(dev.residuals.view(np.uint32), ref.residuals.view(np.uint32))
    assert np.array_equal(dev.status, ref.status)
    assert np.isfinite(dev.residuals).all() and np.isfinite(dev.signals).all()
    raw_idx = design.axes[0].chain.raw_inputs
    inv = status_field(dev.status[:, design.banks.index(("pitch", "mechanical"))], "invalid")
    bad_theta = np.flatnonzero(inv & (1 << raw_idx.index("theta")))
    assert bad_theta.tolist() == list(range(1000, 1050))
    assert np.flatnonzero(inv & (1 << raw_idx.index("beta"))).tolist() == [2000]
    # held: during the NaN stretch theta keeps its last valid value
    sig = design.signals.index(("pitch", "theta"))
    assert (dev.signals[1000:1050, sig] == np.float32(x[999, col["pitch.theta"]])).all()
    # inhibited while invalid and for inhibit_samples after, then healthy again
    M = design.settings.inhibit_samples
    mech = dev.status[:, design.banks.index(("pitch", "mechanical"))]
    assert (status_field(mech[1000:1049 + M], "state") == INHIBITED).all()
    assert (status_field(mech[1049 + M:1990], "state") == 0).all()
    ps = dev.status[:, design.banks.index(("pitch", "power_stage"))]
    assert (status_field(ps[1000:1050], "state") == 0).all()  # the power stage does not read theta
    assert (status_field(ps[3000:3009 + M], "state") == INHIBITED).all()
    assert (status_field(ps[3009 + M:], "state") == 0).all()
    assert (status_field(mech[2000 + M:], "state") == 0).all()
    assert (status_field(dev.status[3005:3005 + M, design.banks.index(("yaw", "mechanical"))], "state")
            == INHIBITED).all()


def test_reset_and_state_are_deterministic(built):
    design, _, lib = built
    x = firmware_inputs(design, run_log("sine", duration=2.0))
    a, b = lib.run(x), lib.run(x)
    assert np.array_equal(a.residuals, b.residuals) and np.array_equal(a.status, b.status)
    c = lib.run(x[:1000])
    d = lib.run(x[1000:], reset=False)
    assert np.array_equal(np.vstack([c.residuals, d.residuals]).view(np.uint32), a.residuals.view(np.uint32))


def test_loader_refuses_a_library_of_another_design(built, tmp_path):
    design, src, lib = built
    other = replace(design, digest="0" * 64)
    with pytest.raises(DeviceError, match="digest"):
        FirmwareLibrary(lib.path, other)


@pytest.mark.skipif(shutil.which("make") is None, reason="make not installed")
def test_sanitizer_build_through_the_makefile_replays_bit_exact(built, tmp_path):
    """``make asan`` (-fsanitize=address,undefined, aborting on any report)
    replays corrupted inputs; its output equals the float32 reference."""
    design, src, _ = built
    work = tmp_path / "proj"
    shutil.copytree(src, work, ignore=shutil.ignore_patterns("build"))
    subprocess.run(["make", "-s", "asan"], cwd=work, check=True, capture_output=True)
    x, _ = corrupted_inputs(design, n=4000)
    (tmp_path / "in.f32").write_bytes(np.ascontiguousarray(x, np.float32).tobytes())
    exe = work / "build" / "fdi_fly_safe_replay_asan"
    run = subprocess.run([str(exe), str(tmp_path / "in.f32"), str(tmp_path / "out.bin")], capture_output=True,
                         text=True)
    assert run.returncode == 0, run.stderr
    nr, nb = len(design.residuals), len(design.banks)
    out = np.frombuffer((tmp_path / "out.bin").read_bytes(), np.uint32).reshape(x.shape[0], nr + nb)
    ref = run_float32(design, x)
    assert np.array_equal(out[:, :nr], ref.residuals.view(np.uint32))
    assert np.array_equal(out[:, nr:], ref.status)


def test_host_build_is_warning_free_with_the_strict_flags(built, tmp_path):
    _, src, _ = built
    for f in ("fdi_fly_safe.c", "fdi_fly_safe_replay.c"):
        run = subprocess.run(["gcc", *FLAGS["strict"], *FLAGS["host"], "-c", "-o", str(tmp_path / "x.o"),
                              str(src / f)], capture_output=True, text=True)
        assert run.returncode == 0 and run.stderr == "", run.stderr


@pytest.mark.skipif(not ARM, reason="arm-none-eabi-gcc/g++ not installed")
def test_fdi_and_teensy_sketch_compile_for_cortex_m7(built, tmp_path):
    _, src, _ = built
    m7 = FLAGS["m7"]
    run = subprocess.run(["arm-none-eabi-gcc", *FLAGS["strict"], *m7, "-c", "-o", str(tmp_path / "fdi.o"),
                          str(src / "fdi_fly_safe.c")], capture_output=True, text=True)
    assert run.returncode == 0 and run.stderr == "", run.stderr
    sketch = ["arm-none-eabi-g++", "-x", "c++", "-std=gnu++17", "-Wall", "-Wextra", "-Werror",
              *[f for f in m7 if f != "-ffp-contract=off"], "-fno-exceptions", "-fno-rtti",
              "-I", str(STUBS), "-I", str(src), "-c", "-o", str(tmp_path / "sketch.o"), str(src / "fly_safe.ino")]
    run = subprocess.run(sketch, capture_output=True, text=True)
    assert run.returncode == 0 and run.stderr == "", run.stderr
    syms = subprocess.run(["arm-none-eabi-nm", str(tmp_path / "sketch.o")], capture_output=True, text=True).stdout
    assert "fdi_fly_safe_step" in syms and "setup" in syms and "loop" in syms
    assert "tf_persist_load" in syms and "tf_persist_store" in syms     # the frame node's EEPROM store


def test_c_status_word_for_every_fired_pattern_follows_the_decision_table(built, tmp_path):
    """The generated status_word() run for every fired pattern of every bank
    (compiled with the generated .c included, so its static functions are
    reachable) gives the state/fault/MULTIPLE of the Python decision logic."""
    from codegen.discrete.evaluation import decision_logic, pack_status
    from codegen.fdi.analysis import decision_table
    design, src, _ = built
    prog = tmp_path / "patterns.c"
    prog.write_text(f'#include "{src / "fdi_fly_safe.c"}"\n#include <stdio.h>\n'
                    "#ifndef FDI_FLY_SAFE_ISOLATION_HOLD\n#define FDI_FLY_SAFE_ISOLATION_HOLD 0u\n#endif\n"
                    "#ifdef FDI_FLY_SAFE_QUIET_FRACTION\n#define QUIET , 0u  /* every residual quiet */\n"
                    "#else\n#define QUIET\n#endif\n"
                    "int main(void)\n{\n    fdi_fly_safe_axis_state_t st = {0};\n    uint32_t b, p, k, w = 0u;\n"
                    "    for (b = 0u; b < FDI_FLY_SAFE_N_BANKS; ++b) {\n"
                    "        for (p = 0u; p < sizeof PATTERN_STATUS[0]; ++p) {\n"
                    "            (void)status_word(&st, b, 0u, 0u QUIET);  /* healthy between patterns */\n"
                    "            for (k = 0u; k <= FDI_FLY_SAFE_ISOLATION_HOLD; ++k) {  /* the pattern held */\n"
                    "                w = status_word(&st, b, p, 0u QUIET);\n            }\n"
                    '            printf("%u %u %u\\n", (unsigned)b, (unsigned)p, (unsigned)w);\n'
                    "        }\n    }\n    return 0;\n}\n")
    exe = tmp_path / "patterns"
    subprocess.run(["gcc", *FLAGS["strict"], *FLAGS["host"], f"-I{src}", str(prog), "-o", str(exe), "-lm"],
                   check=True)
    got = {(int(b), int(p)): int(w) for b, p, w in (ln.split() for ln in
                                                     subprocess.run([str(exe)], capture_output=True, text=True,
                                                                    check=True).stdout.splitlines())}
    _, b = banks()
    for bi, (name, bank) in enumerate(b["pitch"].items()):
        logic = decision_logic(decision_table(bank))
        n = len(logic.residuals)
        for p in range(1 << n):
            state, fault = logic.classify(p)
            expect = int(pack_status(state, fault, p, 0, 0, logic.multiple(p)))
            assert got[(bi, p)] == expect, (name, p)
