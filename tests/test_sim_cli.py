"""``tvcfdi simulate`` (tvcfdi.simulate) and the figures."""
import argparse
from pathlib import Path

import numpy as np
import pytest

import sim_harness as sh
from tvcfdi import simulate as cli
from sim_harness.sim import plots

ROOT = Path(__file__).resolve().parent.parent


def run_cli(argv):
    parser = cli.add_arguments(argparse.ArgumentParser(prog="tvcfdi simulate"))
    return cli.cmd_simulate(parser.parse_args(argv))


def test_simulate_writes_log_and_figures(tmp_path, capsys):
    rc = run_cli(["--experiment", "sine", "--scenario", str(ROOT / "scenarios" / "ma_beta_then_ya.toml"),
                  "--duration", "0.5", "--seed", "4", "--out", str(tmp_path), "--no-progress",
                  "--set", "simulator.disturbances.pulse_rate_hz=0.0", "--param", "amplitude_deg=2.0"])
    assert rc == 0
    npz = tmp_path / "sine-ma_beta_then_ya.npz"
    csv = tmp_path / "sine-ma_beta_then_ya.csv"
    log = sh.load_log(npz)
    assert log.meta["seed"] == 4 and log.meta["scenario"] == "ma_beta_then_ya"
    assert len(log) == 1000 and csv.stat().st_size > 0
    assert log.meta["profile_params"]["amplitude_deg"] == 2.0
    figs = sorted((tmp_path / "sine-ma_beta_then_ya_figures").glob("*.png"))
    assert {p.stem for p in figs} == {"reference", "power_stage_pitch", "power_stage_yaw",
                                      "mechanical_pitch", "mechanical_yaw"}
    assert all(p.stat().st_size > 10_000 for p in figs)
    assert "wrote" in capsys.readouterr().out


@pytest.mark.parametrize("argv, needle", [
    (["--scenario", "SCEN"], "fault[0].magnitude"),
    (["--experiment", "PROF"], "line 3, column pitch_deg"),
    (["--config", "CONF"], "simulator.drive.current_kp"),
    (["--experiment", "wobble"], "unknown experiment"),
    (["--set", "novalue"], "KEY=VALUE"),
    (["--experiment", "sine", "--param", "wobble=1"], "bad parameters"),
    (["--format", "xlsx"], "--format"),
    (["--scenario", "MISSING"], "no such file"),
])
def test_bad_inputs_give_a_clear_error(tmp_path, capsys, argv, needle):
    scen = tmp_path / "scen.toml"
    scen.write_text('[[fault]]\naxis = "pitch"\nsignal = "beta"\ntype = "bias"\nstart_s = 1\n')
    prof = tmp_path / "prof.csv"
    prof.write_text("time_s,pitch_deg\n0,0\n1,x\n")
    conf = tmp_path / "conf.toml"
    text = (ROOT / "configs" / "fly_safe.toml").read_text().replace("current_kp = 0.20", 'current_kp = "fast"')
    conf.write_text(text)
    files = {"SCEN": scen, "PROF": prof, "CONF": conf, "MISSING": tmp_path / "nope.toml"}
    argv = [str(files.get(a, a)) for a in argv]
    rc = run_cli(argv + ["--duration", "0.1", "--out", str(tmp_path / "o"), "--no-plots", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2
    assert needle in err
    for a in argv:
        if a in map(str, files.values()):
            assert a in err   # names the file


def test_residual_hook_adds_panels_with_faults_shaded():
    scen = {"fault": [
        {"axis": "pitch", "signal": "beta", "type": "bias", "magnitude": 0.03, "start_s": 0.1, "stop_s": 0.2},
        {"axis": "pitch", "signal": "y_a", "type": "bias", "magnitude": 0.015, "start_s": 0.15},
        {"axis": "pitch", "signal": "theta", "type": "bias", "magnitude": 1.0, "start_s": 5.0}]}
    log = sh.simulate(experiment="sine", scenario=scen, duration=0.3, progress=False)
    fw = log.firmware_view()
    r = {"r2_MA": fw["pitch.beta"] - 0.0, "r3_MA": log["pitch.y_a"] - 2.1e-3 * log["pitch.theta"]}
    fig = plots.plot_mechanical(log, "pitch", residuals=r)
    axes = fig.get_axes()
    assert len(axes) == 5 and axes[3].get_ylabel() == "r2_MA"
    assert len(axes[3].lines[0].get_xdata()) == fw["time"].size
    assert len(axes[4].lines[0].get_xdata()) == len(log)
    with pytest.raises(ValueError, match="matches neither"):
        plots.plot_power_stage(log, "pitch", residuals={"bad": np.zeros(7)})
    # the two faults inside the run are shaded over their windows, the later one not at all
    spans = sorted(p.get_x() for p in axes[0].patches)
    assert spans == pytest.approx([0.1, 0.15])
    widths = sorted(p.get_width() for p in axes[0].patches)
    assert widths == pytest.approx([0.1, log.time[-1] - 0.15])
    import matplotlib.pyplot as plt
    plt.close("all")
