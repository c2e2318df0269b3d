"""Campaigns (issue 11): the spec parser, the metrics on hand-made status
streams, the counter's critical level against the firmware rule, and small
campaigns end to end (Dask local cluster, a real scheduler, resume after
SIGKILL, a raising run, thresholds)."""
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import tvcfdi.fly_safe_firmware as fw
from tvcfdi.campaign import load_campaign, run_campaign
from tvcfdi.campaign.metrics import BankView, critical_level, evaluate_run
from tvcfdi.campaign.store import ResultStore, StoreError
from tvcfdi.main import main as tvcfdi
from codegen.discrete.evaluation import DETECTED, HEALTHY, INHIBITED, ISOLATED, NO_FAULT, NOT_ISOLABLE, pack_status
from sim_harness.sim.faults import Fault

ROOT = Path(__file__).resolve().parent.parent

SMALL = """
[campaign]
name = "small"
seeds = [5, 6]
detect_window_s = 1.0

[[case]]
name = "free"
experiment = "sine"
axes = ["pitch", "yaw"]
duration_s = 4.0

[[case]]
name = "beta"
experiment = "sine"
duration_s = 4.0
[[case.fault]]
axis = "pitch"
signal = "beta"
type = "bias"
magnitudes = [1.0, 3.0]
unit = "deg"
start_s = 2.0

[[case]]
name = "ps"
experiment = "sine"
duration_s = 4.0
[[case.fault]]
axis = "yaw"
signal = "power_unit"
type = "bias"
magnitude = 3.0
unit = "A"
start_s = 2.0
label = "f1_PS"
"""


def write(tmp_path, text, name="c.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


# --- spec parser ------------------------------------------------------------------

BAD = [
    ('[campaign]\nname="x"\nseeds=[1]\nbogus=1\n[[case]]\nname="a"\n', "campaign.bogus"),
    ('[campaign]\nname="x"\nseeds={start=0}\n[[case]]\nname="a"\n', "campaign.seeds"),
    ('[campaign]\nname="x"\nseeds=[1]\narith="q15"\n[[case]]\nname="a"\n', "campaign.arith"),
    ('[campaign]\nname="x"\nseeds=[1]\n[[case]]\nname="a"\ncolour="red"\n', "case[a].colour"),
    ('[campaign]\nname="x"\nseeds=[1]\n[[case]]\nname="a"\n[[case]]\nname="a"\n', "case[a].name"),
    ('[campaign]\nname="x"\nseeds=[1]\n[[case]]\nname="a"\naxes=["roll"]\n', "case[a].axes"),
    ('[campaign]\nname="x"\nseeds=[1]\n[[case]]\nname="a"\nexperiment="walk"\n', "case[a].experiment"),
    ('[campaign]\nname="x"\nseeds=[1]\n[[case]]\nname="a"\nprofile={speed=3}\n', "case[a].profile.speed"),
    ('[campaign]\nname="x"\nseeds=[1]\n[[case]]\nname="a"\noverrides={"axes.pitch.bench.L_q"=1.0}\n',
     "case[a].overrides.axes.pitch.bench.L_q"),
    ('[campaign]\nname="x"\nseeds=[1]\n[[case]]\nname="a"\noverrides={"sensors.imu.lag_s"="slow"}\n',
     "case[a].overrides.sensors.imu.lag_s"),
    ('[campaign]\nname="x"\nseeds=[1]\n[[case]]\nname="a"\nduration_s=10.0\n[[case.fault]]\naxis="pitch"\n'
     'signal="beta"\ntype="bias"\nmagnitude=1.0\nstart_s=12.0\n', "case[a].fault[0].start_s"),
    ('[campaign]\nname="x"\nseeds=[1]\n[[case]]\nname="a"\n[[case.fault]]\naxis="pitch"\n'
     'signal="beta"\ntype="bias"\nmagnitude=1.0\nmagnitudes=[1.0]\nstart_s=1.0\n', "case[a].fault[0]"),
    ('[campaign]\nname="x"\nseeds=[1]\n[[case]]\nname="a"\n[[case.fault]]\naxis="pitch"\n'
     'signal="beta"\ntype="bias"\nstart_s=1.0\n', "case[a].fault[0].magnitude"),
    ('[campaign]\nname="x"\nseeds=[1]\n[[case]]\nname="a"\nscenario="scenarios/nope.toml"\n', "case[a].scenario"),
    ('[campaign]\nname="x"\nseeds=[1]\n[[case]]\nname="a"\nmode="real"\n', "case[a].mode"),
]


@pytest.mark.parametrize("text, where", BAD)
def test_bad_campaign_exits_2_naming_case_and_key(tmp_path, capsys, text, where):
    spec = write(tmp_path, text)
    assert tvcfdi(["campaign", str(spec), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert where in err and "Traceback" not in err, err
    assert not (tmp_path / "o").exists()


def test_sweeps_expand_into_named_cases(tmp_path):
    c = load_campaign(write(tmp_path, SMALL))
    assert [k.name for k in c.cases] == ["free", "beta@1", "beta@3", "ps"]
    assert c.cases[1].swept == ("beta", 1.0, "deg") and c.cases[1].base == "beta"
    assert c.cases[2].scenario.faults[0].magnitude == pytest.approx(np.radians(3.0))
    assert len(c.runs()) == 8 and c.digest == load_campaign(write(tmp_path, SMALL, "d.toml")).digest


def test_a_case_may_name_a_scenario():
    c = load_campaign({"campaign": {"name": "s", "seeds": [1]},
                       "case": [{"name": "fig18", "scenario": str(ROOT / "scenarios/ma_beta_then_ya.toml")}]})
    case = c.cases[0]
    assert case.experiment == "sine" and [f.label for f in case.scenario.faults] == ["f2_MA", "f3_MA"]


# --- metrics on hand-made streams ---------------------------------------------------

BANK = BankView("pitch", "mechanical", 0, (0, 1, 2), ("r2_MA", "r3_MA", "r1p_MA"), (1.0, 1.0, 1.0),
                (5, 5, 5), ("theta", "beta (f2_MA)", "y_a (f3_MA)"))
PS = BankView("pitch", "power_stage", 1, (3, 4), ("r1_PS", "r2_PS"), (1.0, 1.0), (5, 5),
              ("i_meas_1 (f2_PS)", "i_meas_2", "f1_PS"))


def stream(n, spans):
    """Status words of two banks: ``spans`` = [(bank col, k0, k1, state, fault, multiple)]."""
    st_ = np.full((n, 2), HEALTHY)
    fa = np.full((n, 2), NO_FAULT)
    mu = np.zeros((n, 2), int)
    for col, k0, k1, s, f, m in spans:
        st_[k0:k1, col], fa[k0:k1, col], mu[k0:k1, col] = s, f, m
    return pack_status(st_, fa, 0, 0, 0, mu)


def test_metrics_delays_coverage_wrong_verdicts_and_false_alarms():
    n, dt = 4000, 1e-3
    beta = Fault("pitch", "beta", "bias", start_s=1.0, stop_s=2.0, magnitude=0.1, label="f2_MA")
    status = stream(n, [
        (0, 300, 310, INHIBITED, NO_FAULT, 0),     # after warm-up: inhibited, not an alarm
        (0, 500, 520, DETECTED, NO_FAULT, 0),      # a false alarm (fault-free)
        (0, 1040, 1060, DETECTED, NO_FAULT, 0),    # beta detected 40 ms after onset
        (0, 1060, 1500, ISOLATED, 1, 0),           # ... isolated at 60 ms
        (0, 1500, 1600, ISOLATED, 0, 0),           # wrong: theta named, not active
        (1, 1700, 1800, ISOLATED, 2, 1),           # f1_PS "or several": not a wrong verdict
        (0, 2500, 2600, NOT_ISOLABLE, NO_FAULT, 0),  # within the 1 s recovery: not counted
        (0, 3500, 3550, ISOLATED, 2, 0),           # a false alarm naming y_a
    ])
    res = np.zeros((n, 5))
    res[1000:2000, 1] = 3.0
    m = evaluate_run([BANK, PS], res, status, [beta], dt, warmup=300, detect_window_s=1.0, recovery_s=1.0)
    f = m["faults"][0]
    assert f["detect_ms"] == pytest.approx(40.0) and f["isolate_ms"] == pytest.approx(60.0)
    assert f["first_verdict"] == "detected" and f["bank"] == "mechanical"
    assert f["coverage"] == pytest.approx(560 / 1000)
    assert f["wrong_isolation"] and f["wrong_names"] == ["mechanical: theta"]
    assert f["peak_ratio"] == pytest.approx(3.0)
    episodes = [(e["bank"], round(e["start_s"], 3), e["verdict"]) for e in m["false_alarms"]]
    assert episodes == [("mechanical", 0.5, "detected"), ("mechanical", 3.5, "isolated: y_a (f3_MA)")]
    # fault-free time: (4.0 - 0.3 warm-up - 1.0 active - 1.0 recovery) s, one axis
    assert m["fault_free_s"] == pytest.approx(1.7)
    assert m["inhibited_s"] == pytest.approx(0.010)


def test_an_unmonitored_fault_and_a_missed_one():
    n = 2000
    status = stream(n, [])
    faults = [Fault("pitch", "theta_dot_f", "bias", start_s=0.5, magnitude=1.0),
              Fault("pitch", "i_meas_2", "bias", start_s=0.5, magnitude=1.0)]
    m = evaluate_run([BANK, PS], np.zeros((n, 5)), status, faults, 1e-3, 300)
    a, b = m["faults"]
    assert a["bank"] is None and a["detect_ms"] is None and a["first_verdict"] == "missed"
    assert b["bank"] == "power_stage" and b["detect_ms"] is None and b["coverage"] == 0.0


def counter_fires(a, reset, t, N):
    """The firmware's up/down counter (codegen.discrete.evaluation), written as a loop."""
    c = 0
    for x, r in zip(a, reset):
        if r:
            c = 0
            continue
        c = min(c + 1, N) if x > t else max(c - 1, 0)
        if c == N:
            return True
    return False


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0, 10, allow_nan=False), min_size=1, max_size=120),
       st.integers(1, 12), st.integers(0, 2**31))
def test_critical_level_is_the_firmware_counters(values, N, seed):
    a = np.array(values)
    reset = np.random.default_rng(seed).random(a.size) < 0.1
    L = critical_level(a, reset, N)
    assert not counter_fires(a, reset, L, N)
    if L > 0:
        assert counter_fires(a, reset, np.nextafter(L, -1.0), N)


# --- end to end -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def firmware(tmp_path_factory):
    """The default firmware built once (what every campaign here evaluates with)."""
    from tvcfdi.fly_safe_firmware import generate_fly_safe as generate
    out = tmp_path_factory.mktemp("fw") / "fly_safe"
    generate(out=out, cases=[("short sine", "sine", None)], log=lambda m: None)
    return out


def strip_timing(rows):
    return sorted(({k: v for k, v in r.items() if k != "timing"} for r in rows),
                  key=lambda r: (r["case"], r["seed"]))


def test_dask_local_cluster_equals_the_in_process_loop_and_resume_is_idempotent(tmp_path, firmware):
    spec = load_campaign(write(tmp_path, SMALL))
    a = run_campaign(spec, tmp_path / "a", workers=0, progress=False, firmware_dir=firmware, log=lambda m: None)
    b = run_campaign(spec, tmp_path / "b", workers=2, progress=False, firmware_dir=firmware, log=lambda m: None)
    assert a == b
    assert strip_timing(ResultStore.read(tmp_path / "a")) == strip_timing(ResultStore.read(tmp_path / "b"))
    again = run_campaign(spec, tmp_path / "a", workers=0, progress=False, firmware_dir=firmware,
                         log=lambda m: None)
    assert again == a and len(ResultStore.read(tmp_path / "a")) == 8
    assert json.loads((tmp_path / "a" / "summary.json").read_text()) == a
    beta = a["cases"]["beta@3"]["faults"]["beta"]
    assert beta["trials"] == 2 and beta["detected"] == 2        # 3 deg on beta: caught (Fig. 18 has 2 deg)
    assert a["cases"]["ps"]["faults"]["f1_PS"]["isolated"] == 2
    # after the warm-up: the 300-sample inhibit and r3_MA's 256-sample start-up trim
    assert a["cases"]["free"]["fault_free_s"] == pytest.approx(2 * 2 * (4.0 - 0.556))
    iso = {m: a["cases"][f"beta@{m:g}"]["faults"]["beta"]["isolated"] for m in (1.0, 3.0)}
    assert iso[3.0] == 2
    assert a["min_isolated"]["beta"] == (1.0 if iso[1.0] == 2 else 3.0)   # >= 90 % of 2 trials: both


def test_a_changed_spec_against_a_partial_dir_is_refused(tmp_path, firmware, capsys):
    spec = write(tmp_path, SMALL)
    out = tmp_path / "o"
    run_campaign(load_campaign(spec), out, workers=0, progress=False, firmware_dir=firmware, log=lambda m: None)
    spec.write_text(SMALL.replace("seeds = [5, 6]", "seeds = [5, 7]"))
    assert tvcfdi(["campaign", str(spec), "--out", str(out), "--firmware", str(firmware), "--workers", "0",
                   "--no-progress"]) == 2
    assert "the campaign spec changed" in capsys.readouterr().err
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(StoreError, match="not a campaign directory"):
        run_campaign(load_campaign(spec), foreign, workers=0, progress=False, firmware_dir=firmware)
    assert [p.name for p in foreign.iterdir()] == ["notes.txt"]


def test_a_raising_run_is_recorded_and_the_campaign_completes(tmp_path, firmware, monkeypatch):
    import tvcfdi.campaign.execution as execution
    real = execution.simulate

    def flaky(*args, seed=0, **kwargs):
        if seed == 6:
            raise FloatingPointError("solver diverged")
        return real(*args, seed=seed, **kwargs)

    monkeypatch.setattr(execution, "simulate", flaky)
    s = run_campaign(load_campaign(write(tmp_path, SMALL)), tmp_path / "o", workers=0, progress=False,
                     firmware_dir=firmware, log=lambda m: None)
    assert s["totals"]["runs"] == 8 and s["totals"]["failed"] == 4
    bad = [r for r in ResultStore.read(tmp_path / "o") if not r["ok"]]
    assert {r["seed"] for r in bad} == {6} and all("solver diverged" in r["error"] for r in bad)


KILLABLE = """
[campaign]
name = "long"
seeds = { start = 10, count = 40 }
[[case]]
name = "free"
experiment = "sine"
axes = ["pitch", "yaw"]
duration_s = 8.0
"""


def test_sigkill_midway_then_rerun_gives_the_uninterrupted_summary(tmp_path, firmware):
    spec = write(tmp_path, KILLABLE)
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "tvcfdi.main", "campaign", str(spec), "--out", str(out), "--workers", "0",
           "--no-progress", "--firmware", str(firmware)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120

    def stored():
        return list((out / "runs").glob("part-*.parquet")) if (out / "runs").exists() else []

    while time.time() < deadline and not stored() and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    partial = len(ResultStore.read(out))
    assert 0 < partial < 40, partial
    assert subprocess.run(cmd, cwd=ROOT, capture_output=True).returncode == 0
    whole = run_campaign(load_campaign(spec), tmp_path / "whole", workers=0, progress=False,
                         firmware_dir=firmware, log=lambda m: None)
    assert json.loads((out / "summary.json").read_text()) == whole
    assert strip_timing(ResultStore.read(out)) == strip_timing(ResultStore.read(tmp_path / "whole"))


def test_a_real_dask_scheduler_and_worker_give_the_local_result(tmp_path, firmware):
    sched_file = tmp_path / "scheduler.json"
    env = dict(os.environ, DASK_DISTRIBUTED__WORKER__DAEMON="False")
    scheduler = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                  "--port", "0", "--no-dashboard", "--scheduler-file", str(sched_file)],
                                 cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    worker = None
    try:
        deadline = time.time() + 60
        while not sched_file.exists() and time.time() < deadline:
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nworkers", "1",
                                   "--nthreads", "1", "--no-dashboard"], cwd=ROOT, env=env,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        spec = load_campaign(write(tmp_path, SMALL))
        remote = run_campaign(spec, tmp_path / "r", scheduler=address, progress=False, firmware_dir=firmware,
                              log=lambda m: None)
        local = run_campaign(spec, tmp_path / "l", workers=0, progress=False, firmware_dir=firmware,
                             log=lambda m: None)
        assert remote == local
    finally:
        for p in (worker, scheduler):
            if p is not None:
                p.terminate()
                p.wait(timeout=30)


def test_thresholds_from_a_campaign_make_a_configuration_generate_firmware_takes(tmp_path, firmware, capsys):
    from codegen.config import load_config
    spec = write(tmp_path, """
        [campaign]
        name = "train"
        seeds = [900, 901]
        [thresholds]
        margin = 1.5
        persistence = [20, 50]
        [[case]]
        name = "free"
        experiment = "sine"
        axes = ["pitch", "yaw"]
        duration_s = 5.0
        """)
    out = tmp_path / "trained.toml"
    assert tvcfdi(["thresholds", str(spec), "--out", str(out), "--workers", "0", "--no-progress",
                   "--firmware", str(firmware)]) == 0
    settings_ = load_config(out).fdi
    rows = ResultStore.read(tmp_path / "trained.toml.runs")
    for name, lim in settings_.residuals.items():
        level = max(lv["level"] for r in rows for lv in r["levels"]
                    if lv["residual"] == name and lv["persistence"] == lim.persistence)
        assert lim.persistence in (20, 50)
        assert 1.5 * level <= lim.threshold <= 1.5 * level * 1.1 + 1e-12
    text = out.read_text()
    assert text.startswith('# tvcfdi-thresholds: {"campaign": "train"') and '"seeds": [900, 901]' in text
    # evaluating that configuration on its training seeds is refused
    assert tvcfdi(["campaign", str(spec), "--config", str(out), "--out", str(tmp_path / "e")]) == 2
    assert "were used to design the thresholds" in capsys.readouterr().err
    # a file the tool did not write is not overwritten
    mine = tmp_path / "mine.toml"
    mine.write_text("x = 1\n")
    assert tvcfdi(["thresholds", str(spec), "--out", str(mine), "--workers", "0"]) == 2
    assert mine.read_text() == "x = 1\n"


def test_a_fault_starting_while_its_bank_alarms_is_detected_when_the_pattern_changes():
    n, dt = 3000, 1e-3
    f1 = Fault("pitch", "power_unit", "bias", start_s=0.5, magnitude=3.0, label="f1_PS")
    f2 = Fault("pitch", "i_meas_1", "bias", start_s=1.5, magnitude=3.0, label="f2_PS")
    st_ = np.full((n, 2), HEALTHY)
    fa = np.full((n, 2), NO_FAULT)
    fired = np.zeros((n, 2), int)
    st_[550:, 1], fa[550:, 1], fired[550:, 1] = ISOLATED, 2, 0b01          # r1_PS: f1_PS
    st_[1580:, 1], fa[1580:, 1], fired[1580:, 1] = ISOLATED, 1, 0b11       # r1, r2: i_meas_2 ...
    status = pack_status(st_, fa, fired, 0, 0, np.where(np.arange(n)[:, None] >= 1580, 1, 0))  # ... or several
    m = evaluate_run([BANK, PS], np.zeros((n, 5)), status, [f1, f2], dt, 300)
    a, b = m["faults"]
    assert a["detect_ms"] == pytest.approx(50.0) and a["isolate_ms"] == pytest.approx(50.0)
    assert b["detect_ms"] == pytest.approx(80.0) and b["isolate_ms"] is None
    assert not b["wrong_isolation"]        # "i_meas_2 or several" with MULTIPLE is not a wrong verdict


Q31_SPEC = """
[campaign]
name = "q31"
seeds = [5]
detect_window_s = 1.0
[[case]]
name = "beta"
experiment = "sine"
axes = ["pitch", "yaw"]
duration_s = 4.0
[[case.fault]]
axis = "pitch"
signal = "beta"
type = "bias"
magnitudes = [0.5]
unit = "deg"
start_s = 2.0
"""


def test_arith_option_runs_the_q31_build_with_the_float32_verdicts(tmp_path, firmware):
    """--arith q31 evaluates the q31 C (its own generate-firmware output): the same
    detections, isolations and fault-free time as the float32 build on the same runs."""
    q31 = tmp_path / "fly_safe_q31"
    fw.generate_fly_safe(out=q31, cases=[("short sine", "sine", None)], log=lambda m: None, arith="q31")
    spec = write(tmp_path, Q31_SPEC)
    base = ["campaign", str(spec), "--workers", "0", "--no-progress"]
    assert tvcfdi(base + ["--out", str(tmp_path / "f"), "--firmware", str(firmware)]) == 0
    assert tvcfdi(base + ["--out", str(tmp_path / "q"), "--firmware", str(q31), "--arith", "q31"]) == 0
    f, q = (json.loads((tmp_path / d / "summary.json").read_text()) for d in ("f", "q"))
    assert (f["arith"], q["arith"]) == ("float32", "q31")
    fb, qb = f["cases"]["beta@0.5"], q["cases"]["beta@0.5"]
    assert qb["faults"]["beta"]["isolated"] == fb["faults"]["beta"]["isolated"] == 1
    assert qb["fault_free_s"] == fb["fault_free_s"] and qb["false_alarms"] == fb["false_alarms"] == 0
    with pytest.raises(SystemExit) as bad:         # argparse: usage and exit status 2
        tvcfdi(base + ["--out", str(tmp_path / "x"), "--arith", "q15"])
    assert bad.value.code == 2 and not (tmp_path / "x").exists()
