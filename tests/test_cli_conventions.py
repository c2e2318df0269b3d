"""CLI conventions (issue 25 item 7, issue 23 item 12): --version, a closed
pipe ends quietly, no option listed that always fails, plain help texts,
--no-progress, and identify never overwrites a file it did not write."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tvcfdi import fly_safe_firmware
from tvcfdi.main import build_parser, main

ROOT = Path(__file__).resolve().parent.parent
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
#: a summary.json whose comparison is far larger than a pipe's buffer
_SUMMARY = {"campaign": "c", "firmware_digest": "0" * 64, "totals": {},
            "cases": {f"case {i}": {"false_alarms": 0, "fault_free_s": 10.0, "faults": {}} for i in range(5000)}}


def _subcommands():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return sub.choices


def test_version(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out.startswith("tvcfdi 0.")


@pytest.mark.parametrize("argv", [["analyze", "power-stage"], ["synthesize", "power-stage"], ["compare", "A", "A"]])
def test_a_closed_pipe_ends_quietly(argv, tmp_path):
    if argv[0] == "compare":    # a summary as a campaign writes it, read twice
        import json
        (tmp_path / "summary.json").write_text(json.dumps(_SUMMARY))
        argv = ["compare", str(tmp_path), str(tmp_path)]
    proc = subprocess.Popen([sys.executable, "-m", "tvcfdi.main", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=ENV, cwd=ROOT)
    for _ in range(3):
        proc.stdout.readline()
    proc.stdout.close()                   # what `| head -3` does
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 141 and "Broken pipe" not in err and "Traceback" not in err


def test_generate_firmware_lists_no_arithmetic_it_cannot_generate(capsys):
    with pytest.raises(SystemExit):
        fly_safe_firmware.main(["--help"])
    text = capsys.readouterr().out
    assert "q15" not in text and "{float32,q31}" in text


def test_helps_are_plain_and_their_own():
    choices = _subcommands()
    for name, p in choices.items():
        text = p.format_help()
        assert "`" not in text and ":func:" not in text and ":mod:" not in text, name
    assert choices["thresholds"].description.startswith("Design thresholds")
    assert choices["campaign"].description != choices["thresholds"].description
    for name in ("simulate", "verify", "identify", "campaign", "generate", "replay"):
        assert "--no-progress" in choices[name].format_help(), name


def test_identify_refuses_to_overwrite_a_users_file(tmp_path, capsys):
    """Issue 23 item 12: an existing params.toml the tool did not write is kept (exit 2)."""
    out = tmp_path / "params.toml"
    out.write_text("# my notes\nkey = 1\n")
    assert main(["identify", str(tmp_path / "any.npz"), "--out", str(out), "--no-progress"]) == 2
    assert "was not written by tvcfdi identify" in capsys.readouterr().err
    assert out.read_text() == "# my notes\nkey = 1\n"
    report = tmp_path / "p2_report.md"
    report.write_text("my report\n")
    assert main(["identify", str(tmp_path / "any.npz"), "--out", str(tmp_path / "p2.toml"), "--no-progress"]) == 2
    assert report.read_text() == "my report\n" and not (tmp_path / "p2.toml").exists()


def test_verify_plots_what_came_back(tmp_path, capsys):
    out = tmp_path / "figs"
    assert main(["verify", "--transport", "direct", "--duration", "0.4", "--plot", str(out), "--no-progress"]) == 0
    assert "EQUIVALENT" in capsys.readouterr().out
    assert {p.name for p in out.iterdir()} >= {"power_stage_pitch.png", "mechanical_yaw.png", ".tvcfdi-output"}
