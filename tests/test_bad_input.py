"""Bad input on every command line (issue 15, items 5-7): an error that names
what and where with exit status 2 and no traceback, a warning where the input
is legal but suspicious, and nothing half-written."""
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import sim_harness as sh
from tvcfdi import fly_safe_firmware as fw
from tvcfdi.main import main

EXIT_INTERRUPTED = 130  # 128 + SIGINT

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "fly_safe.toml"
MODEL = ROOT / "examples" / "models" / "power_stage.toml"


def run(argv, capsys, entry=main):
    code = entry(argv)
    out = capsys.readouterr()
    assert "Traceback" not in out.err, out.err
    return code, out.out, out.err


def edited(tmp_path, source, old, new, name="edited.toml"):
    """A copy of ``source`` with the first ``old`` (a regex) replaced by ``new``."""
    text, n = re.subn(old, new, Path(source).read_text(), count=1, flags=re.M)
    assert n == 1, old
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def current_log(tmp_path_factory):
    """A short current-loop identification log (.npz) and its path."""
    d = tmp_path_factory.mktemp("log")
    return sh.simulate(experiment="current_step", progress=False).save(d / "cl.npz")


# -- item 5: an empty run is not a verification; a failed run writes nothing ------------------
@pytest.mark.parametrize("duration", ["0", "-1"])
def test_verify_refuses_an_empty_run(capsys, duration):
    code, out, err = run(["verify", "--duration", duration], capsys)
    assert code == 2 and "EQUIVALENT" not in out
    assert "duration" in err


def test_verify_inputs_refuses_zero_samples():
    from sim_harness.verify.transports.verify import verify_inputs
    with pytest.raises(ValueError, match="no samples"):
        verify_inputs(np.zeros((0, 12), np.float32))


def test_a_failed_simulate_leaves_the_previous_log(tmp_path, capsys):
    argv = ["simulate", "--out", str(tmp_path), "--name", "run", "--no-plots", "--no-progress"]
    assert run(argv + ["--duration", "0.05"], capsys)[0] == 0
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    code, _, err = run(argv + ["--duration", "0"], capsys)
    assert code == 2 and "duration" in err
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


# -- item 6: tracebacks become exit-2 messages naming the key ---------------------------------
def test_zero_denominator_parameter_is_named(tmp_path, capsys):
    model = edited(tmp_path, MODEL, r"L_m = \{ value = 1.0e-3", "L_m = { value = 0")
    for cmd in ("analyze", "synthesize"):
        code, _, err = run([cmd, str(model)], capsys)
        assert code == 2 and "L_m = 0" in err and "[states.i].derivative" in err


def test_huge_model_parameter_is_named(tmp_path, capsys):
    model = edited(tmp_path, MODEL, r"L_m = \{ value = 1.0e-3", "L_m = { value = 1e300")
    code, _, err = run(["synthesize", str(model)], capsys)
    assert code == 2 and "[parameters.L_m].value" in err and "magnitude" in err


@pytest.mark.parametrize("old, new, key", [
    (r"^J_e = 0.85 ", "J_e = 1e300 ", "J_e"),
    (r"^J_e = 0.85 ", "J_e = 1e-300 ", "J_e"),
    (r"^threshold = 0.29 ", "threshold = 1e39 ", "r1_PS.threshold"),
    (r"^sample_rate_hz = .*$", "sample_rate_hz = 1e12", "sample_rate_hz"),
])
def test_extreme_configuration_values_are_named(tmp_path, capsys, old, new, key):
    cfg = edited(tmp_path, CONFIG, old, new)
    code, _, err = run(["--config", str(cfg), "--out", str(tmp_path / "out")], capsys, fw.main)
    assert code == 2 and key in err and str(cfg) in err
    assert not (tmp_path / "out").exists()
    if key == "J_e":
        code, _, err = run(["synthesize", "--config", str(cfg)], capsys)
        assert code == 2 and "J_e" in err


@pytest.mark.parametrize("value", ["inf", "nan", "0", "-2", "1e30"])
def test_simulate_duration_out_of_range(tmp_path, capsys, value):
    code, _, err = run(["simulate", "--duration", value, "--out", str(tmp_path), "--no-plots"], capsys)
    assert code == 2 and "duration" in err
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("key, value", [("sensors.imu.rate_hz", "0"), ("firmware.sample_rate_hz", "0"),
                                        ("sensors.imu.rate_hz", "1e-300"), ("firmware.log_period_s", "-1e-3")])
def test_simulate_rate_override_out_of_range_is_named(tmp_path, capsys, key, value):
    code, _, err = run(["simulate", "--duration", "0.1", "--set", f"{key}={value}", "--out", str(tmp_path),
                        "--no-plots"], capsys)
    assert code == 2 and key in err and not any(tmp_path.iterdir())


def _npz_without_meta(path):
    np.savez(path, time=np.arange(10.0))


def _truncated(path, current_log):
    path.write_bytes(current_log.read_bytes()[:2000])


@pytest.mark.parametrize("name, make, needle", [
    ("nometa.npz", lambda p, _: np.savez(p, time=np.arange(10.0)), "__meta__"),
    ("empty.npz", lambda p, _: p.write_bytes(b""), "empty, truncated"),
    ("truncated.npz", _truncated, "empty, truncated"),
    ("header.csv", lambda p, _: p.write_text("time_s,pitch_deg\n"), "no column names"),
    ("nodata.csv", lambda p, _: p.write_text("# tvcfdi simulation log\n# units: s\ntime\n"), "no data rows"),
])
def test_identify_unreadable_log_is_named(tmp_path, capsys, current_log, name, make, needle):
    log = tmp_path / name
    make(log, current_log)
    code, _, err = run(["identify", str(log), "--out", str(tmp_path / "p.toml"), "--no-report"], capsys)
    assert code == 2 and str(log) in err and needle in err
    assert not (tmp_path / "p.toml").exists()


@pytest.mark.parametrize("fix", ["K_p=0", "K_p=-1", "K_p=inf", "J_e=1e300", "eta=2"])
def test_identify_fix_out_of_range(tmp_path, capsys, current_log, fix):
    code, _, err = run(["identify", str(current_log), "--fix", fix, "--out", str(tmp_path / "p.toml"),
                        "--no-report"], capsys)
    assert code == 2 and f"--fix {fix.split('=')[0]}" in err
    assert not (tmp_path / "p.toml").exists()


def test_verify_unknown_can_interface(capsys):
    code, _, err = run(["verify", "--transport", "can", "--can-interface", "bogus", "--duration", "0.05"], capsys)
    assert code == 2 and "'bogus'" in err


def test_verify_with_a_config_the_committed_c_was_not_made_from(tmp_path, capsys):
    cfg = edited(tmp_path, CONFIG, r"^threshold = 0.29 ", "threshold = 0.30 ")
    code, out, err = run(["verify", "--config", str(cfg), "--duration", "0.05"], capsys)
    assert code == 2 and "generate-firmware --config" in err and "EQUIVALENT" not in out


def test_binary_config_names_the_file(tmp_path, capsys):
    cfg = tmp_path / "binary.toml"
    cfg.write_bytes(bytes(range(128, 256)))
    code, _, err = run(["synthesize", "--config", str(cfg)], capsys)
    assert code == 2 and str(cfg) in err and "UTF-8" in err
    code, _, err = run(["simulate", "--config", str(cfg), "--out", str(tmp_path), "--no-plots"], capsys)
    assert code == 2 and str(cfg) in err and "UTF-8" in err
    code, _, err = run(["--config", str(cfg), "--out", str(tmp_path / "out")], capsys, fw.main)
    assert code == 2 and str(cfg) in err


def _interrupt(*_a, **_k):
    raise KeyboardInterrupt


@pytest.mark.parametrize("entry, argv, patch", [
    (main, ["synthesize", "power-stage"], ("tvcfdi.main.synthesize", None)),
    (main, ["simulate", "--no-plots"], ("tvcfdi.simulate.simulate", None)),
    (fw.main, [], ("tvcfdi.fly_safe_firmware.generate_fly_safe", None)),
    ("tvcfdi.simulate", ["--no-plots"], ("tvcfdi.simulate.simulate", None)),
])
def test_ctrl_c_is_one_line_and_exit_130(capsys, monkeypatch, entry, argv, patch):
    monkeypatch.setattr(patch[0], _interrupt)
    if entry == "tvcfdi.simulate":
        from tvcfdi.simulate import main as entry
    code, out, err = run(argv, capsys, entry)
    assert code == EXIT_INTERRUPTED and err.strip().endswith("interrupted") and len(err.strip().splitlines()) == 1


def test_sigint_on_a_running_command(tmp_path):
    """A real Ctrl-C (SIGINT) during a long simulation, once its progress bar
    shows it is running: one line, status 130, nothing written."""
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from tvcfdi.main import main; sys.exit(main())",
                             "simulate", "--duration", "600", "--no-plots", "--out", str(tmp_path)],
                            stderr=subprocess.PIPE, cwd=ROOT)
    first = proc.stderr.read(1)                     # the progress bar: the simulation is running
    time.sleep(2)                                   # well inside the kernel loop, past the bar's creation
    proc.send_signal(signal.SIGINT)
    err = (first + proc.stderr.read()).decode()
    proc.wait(timeout=60)
    assert proc.returncode == EXIT_INTERRUPTED, err
    lines = [ln.strip() for ln in re.split(r"[\r\n]", err) if ln.strip()]
    assert "Traceback" not in err and lines[-1] == "tvcfdi: interrupted"
    assert not any(tmp_path.iterdir())


# -- item 7: bad input accepted silently ------------------------------------------------------
@pytest.mark.parametrize("spec, needle", [
    ("[[0.5,1]]", "0.5"), ("[[2,0]]", "2"), ("[[true,false]]", "True"),
    ('[["1","0"]]', "'1'"),
])
def test_spec_entries_must_be_0_or_1(capsys, spec, needle):
    code, _, err = run(["synthesize", "power-stage", "--spec", spec], capsys)
    assert code == 2 and "--spec" in err and needle in err


def test_unknown_analog_input_is_named(tmp_path):
    from codegen.config import ConfigError, load_config
    from codegen.apps.fly_safe import fly_safe_design as design_firmware
    cfg = edited(tmp_path, CONFIG, r'^analog_inputs = \["i_ref"', 'analog_inputs = ["i_rfe", "i_ref"')
    with pytest.raises(ConfigError, match=r"analog_inputs: \['i_rfe'\]"):
        design_firmware(load_config(cfg))


def test_set_unknown_key_is_refused(tmp_path, capsys):
    code, _, err = run(["simulate", "--duration", "0.1", "--set", "bogus.key=1", "--out", str(tmp_path),
                        "--no-plots"], capsys)
    assert code == 2 and "bogus.key" in err and not any(tmp_path.iterdir())


def test_faults_after_the_end_of_the_run_warn(tmp_path, capsys):
    scen = tmp_path / "late.toml"
    scen.write_text('[scenario]\nname = "late"\nduration_s = 0.5\n[[fault]]\naxis = "pitch"\n'
                    'signal = "i_meas_1"\ntype = "bias"\nmagnitude = 3.0\nstart_s = 10.0\n')
    with pytest.warns(UserWarning, match=r"fault\[0\] \(pitch i_meas_1\) starts at 10 s.*never injected"):
        sh.simulate(scenario=scen, progress=False)
    code, _, err = run(["simulate", "--scenario", str(scen), "--out", str(tmp_path / "o"), "--no-plots"], capsys)
    assert code == 0 and err.count("warning:") == 1 and "never injected" in err


def test_verify_m7_with_the_direct_transport_is_refused(capsys):
    code, out, err = run(["verify", "--target", "m7", "--transport", "direct", "--duration", "0.05"], capsys)
    assert code == 2 and "--transport serial" in err and "EQUIVALENT" not in out


def test_huge_model_order_is_refused_quickly(tmp_path, capsys):
    model = tmp_path / "big.toml"
    model.write_text('[model]\nname = "big"\n[controls]\nu = {}\n[faults]\nf = {}\n'
                     '[outputs]\ny = { equation = "u/(s+1)^100000 + f" }\n')
    t0 = time.perf_counter()
    code, _, err = run(["analyze", str(model)], capsys)
    assert code == 2 and "limit 64" in err and "[outputs.y].equation" in err
    assert time.perf_counter() - t0 < 30


def test_direct_verification_leaves_no_temporary_directory(tmp_path, monkeypatch):
    import tempfile
    from sim_harness.verify.transports.verify import verify
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    monkeypatch.setattr(tempfile, "tempdir", None)
    assert verify(duration=0.05).bit_exact
    assert not [p for p in tmp_path.iterdir() if p.name.startswith("tvcfdi-direct-")]
    assert os.environ["TMPDIR"] == str(tmp_path)


@pytest.mark.parametrize("cmd", ["simulate", "verify"])
def test_negative_seed_is_an_option_error(tmp_path, capsys, cmd):
    with pytest.raises(SystemExit) as exc:
        main([cmd, "--seed", "-1", "--duration", "0.05"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "argument --seed: -1 is negative" in err and "Traceback" not in err


@pytest.mark.parametrize("param", ["amplitude_deg=inf", "amplitude_deg=nan"])
def test_non_finite_experiment_parameter_is_named(tmp_path, capsys, param):
    code, _, err = run(["simulate", "--param", param, "--duration", "0.05", "--out", str(tmp_path), "--no-plots"],
                       capsys)
    assert code == 2 and "amplitude_deg" in err and not any(tmp_path.iterdir())


@pytest.mark.parametrize("suffix, writer", [(".csv", "savetxt"), (".npz", "savez_compressed")])
def test_an_interrupted_log_save_keeps_the_previous_file(tmp_path, monkeypatch, suffix, writer):
    log = sh.simulate(duration=0.02, progress=False)
    path = log.save(tmp_path / f"run{suffix}")
    before = path.read_bytes()

    def half_then_interrupt(target, *a, **k):
        Path(target if isinstance(target, (str, Path)) else target.name).write_bytes(b"half")
        raise KeyboardInterrupt
    monkeypatch.setattr(np, writer, half_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        sh.simulate(duration=0.03, progress=False).save(path)
    assert path.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == [path.name]
