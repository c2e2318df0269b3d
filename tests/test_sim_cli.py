"""``tvcfdi simulate`` (tvcfdi.simulate) and the figures."""
import argparse
from pathlib import Path

import numpy as np
import pytest

import sim_harness as sh
from tvcfdi import simulate as cli

ROOT = Path(__file__).resolve().parent.parent


def run_cli(argv):
    parser = cli.add_arguments(argparse.ArgumentParser(prog="tvcfdi simulate"))
    return cli.run(parser.parse_args(argv))


def test_simulate_writes_log_and_figures(tmp_path, capsys):
    rc = run_cli(["--experiment", "sine", "--scenario", str(ROOT / "scenarios" / "ma_beta_then_ya.toml"),
                  "--duration", "0.5", "--seed", "4", "--out", str(tmp_path), "--no-progress",
                  "--set", "simulator.disturbances.pulse_rate_hz=0.0", "--param", "amplitude_deg=2.0",
                  "--format", "parquet,npz,csv"])
    assert rc == 0
    npz = tmp_path / "sine-ma_beta_then_ya.npz"
    csv = tmp_path / "sine-ma_beta_then_ya.csv"
    log = sh.load_log(tmp_path / "sine-ma_beta_then_ya.parquet")
    assert all(np.array_equal(log[c], sh.load_log(npz)[c]) for c in log.keys())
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


def test_simulate_never_overwrites_a_users_file(tmp_path, capsys):
    """Issue 23 item 12: a user's DIR/step.csv survives; DIR is refused (exit 2), nothing written."""
    out = tmp_path / "o"
    out.mkdir()
    (out / "step.csv").write_text("my own data\n")
    rc = run_cli(["--experiment", "step", "--duration", "0.05", "--out", str(out), "--format", "csv",
                  "--no-plots", "--no-progress"])
    assert rc == 2 and "did not create (step.csv)" in capsys.readouterr().err
    assert (out / "step.csv").read_text() == "my own data\n" and sorted(p.name for p in out.iterdir()) == ["step.csv"]


def test_simulate_adds_runs_beside_its_earlier_ones(tmp_path):
    out = tmp_path / "o"
    for exp in ("step", "sine"):
        assert run_cli(["--experiment", exp, "--duration", "0.05", "--out", str(out), "--no-plots",
                        "--no-progress"]) == 0
    assert {p.name for p in out.iterdir()} == {".tvcfdi-output", "step.parquet", "sine.parquet"}
    assert run_cli(["--experiment", "step", "--duration", "0.1", "--out", str(out), "--no-plots",
                    "--no-progress"]) == 0     # its own file is replaced
    assert len(sh.load_log(out / "step.parquet")) == 200
