"""The tvcfdi command line: analyze, synthesize, errors, help."""
import json
import subprocess

import pytest

from tvcfdi.main import main


def run(argv, capsys):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_analyze_json_has_faults_and_strong_specs(capsys):
    code, out, _ = run(["analyze", "power-stage", "--json"], capsys)
    data = json.loads(out)
    assert code == 0
    assert data["faults"] == ["f1_PS", "f2_PS"]
    assert sorted(map(tuple, data["achievable_specs"])) == [(0, 1), (1, 0), (1, 1)]


def test_analyze_text_reports_isolability(capsys):
    code, out, _ = run(["analyze", "mechanical-eq15", "--axis", "yaw"], capsys)
    assert code == 0
    assert "f2_MA and f3_MA are not isolable" in out


def test_synthesize_prints_filters_signature_and_table(capsys):
    code, out, _ = run(["synthesize", "mechanical"], capsys)
    assert code == 0
    assert "r2_MA (order 2" in out and "r3_MA (order 0" in out
    assert "decision table" in out and "isolation:" in out


def test_synthesize_json_with_spec(capsys):
    code, out, _ = run(["synthesize", "power-stage", "--json", "--spec", "[[1,1]]"], capsys)
    data = json.loads(out)
    (bank,) = data.values()
    assert code == 0 and bank["signature"] == [[1, 1]]


@pytest.mark.parametrize("argv, message", [
    (["analyze", "no-such-model"], "unknown model"),
    (["synthesize", "power-stage", "--spec", "[[1,0,1]]"], "columns"),
    (["synthesize", "power-stage", "--spec", "not json"], "--spec"),
    (["analyze", "power-stage", "--axis", "roll"], "no axis 'roll'"),
    (["analyze", "power-stage", "--config", "/nonexistent.toml"], "no such configuration"),
    (["synthesize", "mechanical-eq15", "--spec", "[[1,0,0]]"], "cannot detect f1_MA"),
])
def test_errors_exit_nonzero_with_a_message(capsys, argv, message):
    code, out, err = run(argv, capsys)
    assert code == 2 and message in err and out == ""


def test_model_file_through_the_cli(capsys):
    from pathlib import Path
    path = Path(__file__).resolve().parent.parent / "examples" / "models" / "unstable_tf.toml"
    code, out, _ = run(["analyze", str(path), "--json"], capsys)
    assert code == 0 and json.loads(out)["achievable_specs"]
    code, out, _ = run(["synthesize", str(path)], capsys)
    assert code == 0 and "order 1" in out


def test_console_script_help_lists_every_subcommand():
    out = subprocess.run(["tvcfdi", "--help"], capture_output=True, text=True, check=True).stdout
    for cmd in ("analyze", "synthesize"):
        assert cmd in out


def test_simulate_plots_the_generated_residuals(tmp_path, capsys):
    """tvcfdi simulate runs the configuration's FDI on the log (residuals,
    thresholds, status at the 1 kHz ticks) and adds them to the paper-style figures."""
    from sim_harness import simulate
    from tvcfdi.simulate import fdi_of_log

    log = simulate(None, experiment="sine", duration=1.0, progress=False)
    fdi = fdi_of_log(None, log)
    names = {(a, b.name): [s.name for s in b.sections] for a, b, _, _ in fdi.banks()}
    assert names[("pitch", "power_stage")] == ["r1_PS", "r2_PS"]
    assert names[("pitch", "mechanical")] == ["r2_MA", "r3_MA", "r1p_MA"]
    ticks = int(log["tick"].astype(bool).sum())
    assert fdi.residuals.shape == (ticks, 10) and fdi.status.shape == (ticks, 4)
    code, out, _ = run(["simulate", "--experiment", "sine", "--duration", "1", "--out", str(tmp_path),
                        "--format", "npz", "--no-progress"], capsys)
    assert code == 0 and (tmp_path / "sine_figures" / "mechanical_pitch.png").exists()
