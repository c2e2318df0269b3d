"""``tvcfdi generate``: every model in examples/models/ to C, bit-exact, with
the signature its spec asks for, built for the Cortex-M7, and the C contract
held-out checks rely on (input order, header macros, ``make replay``)."""
from __future__ import annotations

import json
import re
import shlex
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tvcfdi.main import main as tvcfdi
from codegen.fdi.model_file import load_model_file
from tvcfdi.model_firmware import generate_model
from sim_harness.verify.reference import run_float32

ROOT = Path(__file__).resolve().parent.parent
MODELS = sorted((ROOT / "examples" / "models").glob("*.toml"))


def recommended(path):
    """The ``# tvcfdi generate ...`` line of a model file's header:
    (spec rows, freqs, configuration path or None)."""
    line = next((ln[1:].strip() for ln in path.read_text().splitlines()
                 if ln.startswith("# tvcfdi generate")), None)
    assert line, f"{path.name}: its header names no `tvcfdi generate` command"
    argv = shlex.split(line)
    spec = json.loads(argv[argv.index("--spec") + 1])
    freqs = None if "--weak" in argv else (
        [float(x) for x in argv[argv.index("--freqs") + 1].split(",")] if "--freqs" in argv else (0,))
    config = ROOT / argv[argv.index("--config") + 1] if "--config" in argv else None
    return spec, freqs, config


#: one example per class of plant generate takes without a configuration (docs/generate.md, Plants)
PLANT_CLASSES = {"rigid-body mode": "two_mass_servo.toml", "lightly damped mode": "flexure_stage.toml",
                 "unstable plant": "unstable_tf.toml", "stiff plant": "motor_thermal.toml",
                 "static model": "pressure_triplex.toml", "several time scales": "battery_cell.toml"}


def test_every_example_model_names_its_command():
    assert len(MODELS) >= 7    # the Fly Safe stages, three of other domains and more
    for path in MODELS:
        recommended(path)
    assert set(PLANT_CLASSES.values()) <= {p.name for p in MODELS}
    assert all(recommended(ROOT / "examples" / "models" / n)[2] is None for n in PLANT_CLASSES.values())


_ONCE = {}


def _generated_once(path, tmp_path_factory):
    """``(summary, out dir)`` of an example model by its header command, float32:
    generated once per session."""
    if path.name not in _ONCE:
        spec, freqs, config = recommended(path)
        d = tmp_path_factory.mktemp(path.stem)
        _ONCE[path.name] = (generate_model(path, spec, d / "c", freqs=freqs, config_path=config,
                                           log=lambda m: None), d / "c")
    return _ONCE[path.name]


@pytest.mark.parametrize("name", [p.name for p in MODELS])
def test_example_model_to_verified_c(name, tmp_path, tmp_path_factory):
    """One test per model, so that each is generated once per session (also
    under pytest-xdist): the signature, permanent isolation, the C contract."""
    summary, out = _generated_once(ROOT / "examples" / "models" / name, tmp_path_factory)
    _bit_exact_with_the_spec_signature(summary, out, name)
    _permanent_faults_stay_isolated_and_the_report_names_what_set_each_threshold(summary, out)
    _c_contract_inputs_macros_and_replay(summary, out, name, tmp_path)


def _bit_exact_with_the_spec_signature(summary, out, name):
    spec, _, _ = recommended(ROOT / "examples" / "models" / name)
    assert summary.bit_exact and len(summary.cases) == 1 + load_model_file(ROOT / "examples" / "models" / name).mf
    check = summary.checked["model_check"]
    assert [r["observed"] for r in check["rows"]] == [r["spec"] for r in check["rows"]]
    assert [r["spec"] for r in check["rows"]] == spec
    assert summary.m7_size is not None and summary.m7_size["text"] > 0   # CI installs arm-none-eabi
    report = (out / "report.md").read_text()
    assert "Verification on the model's own simulation" in report and "tvcfdi generate" in report
    inos = list((out / "sketch").glob("*/*.ino"))                      # the Teensy sketch, its own folder
    assert len(inos) == 1 and inos[0].stem == inos[0].parent.name
    assert not any(p.suffix in (".ino", ".cpp") for p in out.iterdir())


ARM = shutil.which("arm-none-eabi-gcc") and shutil.which("arm-none-eabi-g++")


@pytest.mark.skipif(not ARM, reason="arm-none-eabi-gcc/g++ not installed (.ci/run installs them)")
@pytest.mark.parametrize("name", ["dc_motor_speed.toml", "power_stage.toml"])
def test_model_sketch_links_for_the_m7_and_logs_its_hooks_on_the_host(name, tmp_path, tmp_path_factory):
    """A user's model gets the bench sketch too (docs/sketch.md): weak hooks
    per reading; it links for the Cortex-M7, and on the host (stand-ins)
    the unwired hooks' NaN readings reach the SD log and the FDI marks every
    reading invalid, never a healthy verdict on readings it does not have."""
    import teensy_standin as ts
    from codegen.discrete.evaluation import status_field
    from sim_harness.sim.sdlog import read_sd_log
    from sim_harness.verify.transports.auth import key_header, load_key
    summary, out = _generated_once(ROOT / "examples" / "models" / name, tmp_path_factory)
    sketch = next((out / "sketch").glob("*/*.ino")).parent
    key = tmp_path / "key.h"
    key.write_text(key_header(load_key()))
    ts.build(sketch, tmp_path / "m7", key, target="m7")
    prog = ts.build(sketch, tmp_path / "host", key)
    sd = tmp_path / "sd"
    sd.mkdir()
    ts.write_stimulus(tmp_path / "stim.bin", [], [], [])
    for port in ("fault", "imu"):
        ts.write_script(tmp_path / f"{port}.txt", [])
    run = subprocess.run([str(prog), "--seconds", "0.5", "--stimulus", str(tmp_path / "stim.bin"), "--sd", str(sd),
                          "--fault-in", str(tmp_path / "fault.txt"), "--fault-out", str(tmp_path / "out.txt"),
                          "--imu-in", str(tmp_path / "imu.txt")], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    log = read_sd_log(sd / "FDI00000.BIN")
    d = summary.design
    assert log.meta["digest"] == d.digest and len(log) > 0
    for axis, reading in d.raw_inputs:
        assert np.all(np.isnan(log[f"{axis}.{reading}"]))
    word = log[f"{d.banks[0][0]}.status_{d.banks[0][1]}"][log["tick"]].astype(np.uint32)
    n_raw = len(d.raw_inputs)
    assert np.all(status_field(word, "invalid") == (1 << n_raw) - 1)


def _permanent_faults_stay_isolated_and_the_report_names_what_set_each_threshold(summary, out):
    """Once a permanent test fault that its residuals see at DC is isolated, the
    bank says so to the end of the run (the worked example flickered:
    "isolated @9.41 s, healthy @9.7 s, isolated @10.79 s"); the report's least
    threshold of every derived residual names its term."""
    check = summary.checked["model_check"]
    report = (out / "report.md").read_text()
    for fault in check["steady"]:
        line = next(ln for ln in report.splitlines() if ln.startswith(f"- {fault} step:"))
        if "isolated" not in line:          # a pattern no single fault explains (weak isolation)
            continue
        after = line[line.index("isolated"):]
        assert "healthy" not in after and after.split(", ")[-1].startswith("isolated"), line
    assert all(r["term"] in ("fault-free peak", "float32 rounding", "leakage") for r in check["least"])
    if "derived for" in check["rule"]:
        assert "set by" in report and len(check["least"]) == len(check["rows"])


def test_the_worked_example_is_clean(tmp_path_factory):
    """examples/models/unstable_tf.toml: each sensor fault isolated once, for good,
    and nothing else; the first report a new user reads."""
    path = ROOT / "examples" / "models" / "unstable_tf.toml"
    summary, out = _generated_once(path, tmp_path_factory)
    check = summary.checked["model_check"]
    assert check["steady"] == ["f1", "f2"]
    report = (out / "report.md").read_text()
    for fault, label in (("f1", "y1 (f1)"), ("f2", "y2 (f2)")):
        line = next(ln for ln in report.splitlines() if ln.startswith(f"- {fault} step:"))
        states = [s.split(" @")[0].strip() for s in line.split(":", 2)[2].split(",")]
        assert states == ["inhibited", "healthy", f"isolated: {label}"], line
    assert "- fault-free: every bank healthy" in report


def _c_contract_inputs_macros_and_replay(summary, out, name, tmp_path):
    """Inputs = outputs then controls in file order; the header's totals; the
    replay tool's rows equal the float32 reference bit for bit."""
    model = load_model_file(ROOT / "examples" / "models" / name)
    d = summary.design
    names = [s.name for s in model.outputs] + [s.name for s in model.controls]
    assert [n for _, n in d.raw_inputs] == names
    upper = re.sub(r"\W+", "_", d.name).upper()
    header = next(out.glob("fdi_*.h"))
    probe = tmp_path / "probe.c"
    probe.write_text(f'#include <stdio.h>\n#include "{header.name}"\nint main(void) {{ printf("%u %u %u", '
                     f"(unsigned)FDI_{upper}_N_INPUTS_TOTAL, (unsigned)FDI_{upper}_N_RESIDUALS_TOTAL, "
                     f"(unsigned)FDI_{upper}_N_STATUS_TOTAL); return 0; }}\n")
    exe = tmp_path / "probe"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-I", str(out), "-o", str(exe),
                    str(probe)], check=True)
    totals = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()
    assert [int(x) for x in totals] == [len(names), len(d.residuals), 1]
    subprocess.run(["make", "-s", "-C", str(out), "replay"], check=True, capture_output=True)
    replay = out / "build" / f"fdi_{upper.lower()}_replay"
    rng = np.random.default_rng(7)
    rows = np.cumsum(rng.standard_normal((500, len(names))), axis=0).astype(np.float32)
    (tmp_path / "in.bin").write_bytes(rows.tobytes())
    subprocess.run([str(replay), str(tmp_path / "in.bin"), str(tmp_path / "out.bin")], check=True)
    raw = np.frombuffer((tmp_path / "out.bin").read_bytes(), np.uint8).reshape(500, -1)
    nres = len(d.residuals)
    res = raw[:, :4 * nres].copy().view(np.float32)
    status = raw[:, 4 * nres:].copy().view(np.uint32)
    ref = run_float32(d, rows)
    assert (res.view(np.uint32) == ref.residuals.view(np.uint32)).all()
    assert (status == ref.status).all()


@pytest.mark.parametrize("name", ["mechanical.toml", "aircraft_short_period.toml"])
def test_q31_of_a_model_is_bit_exact(tmp_path, name):
    path = ROOT / "examples" / "models" / name
    spec, freqs, config = recommended(path)
    summary = generate_model(path, spec, tmp_path / "q", freqs=freqs, config_path=config, arith="q31",
                             log=lambda m: None)
    assert summary.bit_exact and summary.worst < 0.01
    check = summary.checked["model_check"]
    assert [r["observed"] for r in check["rows"]] == spec
    subprocess.run(["make", "-s", "-C", str(tmp_path / "q"), "all", "m7"], check=True, capture_output=True)


def test_configured_thresholds_are_used_and_a_failed_check_keeps_the_old_output(tmp_path, capsys):
    model = ROOT / "examples" / "models" / "unstable_tf.toml"
    out = tmp_path / "c"
    assert tvcfdi(["generate", "--model", str(model), "--spec", "[[1,0],[0,1]]", "--out", str(out), "--quiet"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    thr = float(re.search(r"\| unstable_plant\.r_f1 \| \d+ \| [^|]+ \| ([^ |]+) \|", (out / "report.md").read_text())[1])
    cfg = tmp_path / "fdi.toml"
    # a configured test fault far below a configured threshold: the signature check fails
    cfg.write_text("[fdi.residuals.r_f1]\nthreshold = %r\npersistence = 3\n"
                   "[simulation.fault_size]\nf1 = 1e-9\n" % (thr * 10))
    code = tvcfdi(["generate", "--model", str(model), "--spec", "[[1,0],[0,1]]", "--config", str(cfg),
                   "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 1 and "observed fault signature" in err and "previous output left in place" in err
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    cfg.write_text("[fdi.residuals.r_f1]\nthreshold = %r\npersistence = 3\n" % (thr * 1.5))
    assert tvcfdi(["generate", "--model", str(model), "--spec", "[[1,0],[0,1]]", "--config", str(cfg),
                   "--out", str(out), "--quiet"]) == 0
    report = (out / "report.md").read_text()
    assert f"| {thr * 1.5:g} | 3 |" in report and "derived for r_f2" in report


@pytest.mark.parametrize("argv, words", [
    (["--model", "nope.toml", "--spec", "[[1]]"], ["nope.toml"]),
    (["--model", "{m}", "--spec", "[[1,0,1]]"], ["3 columns", "2 faults"]),
    (["--model", "{m}", "--spec", "[[2,0]]"], ["row 0", "2"]),
    (["--model", "{m}", "--spec", "[[1,0]]", "--freqs", "x"], ["--freqs"]),
    (["--model", "{m}", "--spec", "[[1,0]]", "--config", "{bad_table}"], ["unknown table", "fdl"]),
    (["--model", "{m}", "--spec", "[[1,0]]", "--config", "{bad_sim}"], ["fault_size", "f9"]),
    (["--model", "{m}", "--spec", "[[1,0]]", "--config", "{bad_thr}"], ["residuals.r_f1.threshold"]),
    (["--model", "{m}", "--spec", "[[1,0]]", "--config", "{bad_rate}"], ["sample_rate_hz"]),
    (["--model", "{m}", "--spec", "[[1,0]]", "--rate", "0"], ["--rate"]),
    (["--model", "{m}", "--spec", "[[1,0]]", "--config", "{bad_noise}"], ["noise_sigma", "u", "outputs"]),
])
def test_bad_input_exits_2_naming_what(tmp_path, capsys, argv, words):
    files = {"bad_table": "[fdl]\nx = 1\n", "bad_sim": "[simulation.fault_size]\nf9 = 1.0\n",
             "bad_thr": "[fdi.residuals.r_f1]\nthreshold = -1\npersistence = 3\n",
             "bad_rate": "[firmware]\nsample_rate_hz = 'fast'\n",
             "bad_noise": "[simulation.noise_sigma]\nu = 0.1\n"}
    subst = {"m": str(ROOT / "examples" / "models" / "unstable_tf.toml")}
    for k, text in files.items():
        (tmp_path / f"{k}.toml").write_text(text)
        subst[k] = str(tmp_path / f"{k}.toml")
    out = tmp_path / "c"
    code = tvcfdi(["generate", *[a.format(**subst) for a in argv], "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and all(w in err for w in words), err
    assert not out.exists()


BASE = """[model]
name = "base"
[parameters]
a = { value = 2.0, unit = "1/s" }
[states]
x = { unit = "-", derivative = "-a*x + u + d + f1" }
[controls]
u = {}
[disturbances]
d = {}
[faults]
f1 = {}
f2 = {}
f3 = {}
[outputs]
y1 = { equation = "x + f2" }
y2 = { equation = "x + f3" }
y3 = { equation = "u + f1" }
"""


@pytest.mark.parametrize("model, spec, extra, config, code, words", [
    (BASE, "[[1,0,0],[1,0,0]]", [], None, 2, ["spec rows", "same"]),
    (BASE.replace('y2 = {', 'Y1 = {'), "[[1,0,0],[0,1,1]]", [], None, 2, ["'y1'", "'Y1'", "C identifier"]),
    ("[model]\nname = \"third\"\n[controls]\nu = {}\n[faults]\nf1 = {}\nf2 = {}\n[outputs]\n"
     "y1 = { equation = \"u/(s+1)^3 + f1\" }\ny2 = { equation = \"u + f2\" }\n", "[[1,0]]", [], None, 2,
     ["order 3", "biquad"]),
    ("[model]\nname = \"stiff\"\n[controls]\nu = {}\n[faults]\nf1 = {}\nf2 = {}\n[outputs]\n"
     "y1 = { equation = \"u/((s+1e-3)*(s+1e4)) + f1\" }\ny2 = { equation = \"u/(s+1e-3) + f2\" }\n",
     "[[1,0],[0,1]]", [], None, 1, ["too stiff for float32", "--rate at most"]),
    # poles at 1e-12 and 1e12 rad/s: a residual pole at exactly z = 1 in float32 passed (issue 23, item 13)
    ("[model]\nname = \"wide\"\n[parameters]\na = 1e-12\nb = 1e12\n[controls]\nu = {}\n[faults]\nf1 = {}\n"
     "f2 = {}\n[outputs]\ny1 = { equation = \"u/((s + a)*(s + b)) + f1\" }\ny2 = { equation = \"u/(s + a) + f2\" }\n",
     "[[1,0],[0,1]]", [], None, 1, ["r_f2", "not inside the unit circle", "ramps without bound", "--poles"]),
    (BASE, "[[1,0,0],[0,1,1]]", [], "[fdi.residuals.r_nope]\nthreshold = 1.0\npersistence = 2\n", 2,
     ["r_nope", "not residuals"]),
    (BASE, "[[1,0,0],[0,1,1]]", [], "[fdi.input_range]\ny1 = [-1e-9, 1e-9]\n", 2,
     ["input_range].y1", "fault-free simulated y1"]),
    (BASE, "[[1,0,0],[0,1,1]]", [], "[meta]\nname = \"x y\"\n", 2, ["[meta]", "C identifier"]),
    (BASE, "[[1,0,0],[0,1,1]]", [], "[simulation.amplitude]\nu = -1.0\n", 2, ["amplitude", "negative"]),
    (BASE, "[[1,0,0],[0,1,1]]", ["--weak", "--freqs", "1"], None, 2, ["--weak", "--freqs"]),
    (BASE, "[[1,0,0],[0,1,1]]", [], "[fixedpoint]\nbogus = 1\n", 2, ["[fixedpoint]", "bogus"]),
])
def test_a_model_or_configuration_the_c_cannot_serve_is_refused(tmp_path, capsys, model, spec, extra, config,
                                                               code, words):
    (tmp_path / "m.toml").write_text(model)
    argv = ["generate", "--model", str(tmp_path / "m.toml"), "--spec", spec, *extra, "--out", str(tmp_path / "c"),
            "--quiet"]
    if config is not None:
        (tmp_path / "fdi.toml").write_text(config)
        argv += ["--config", str(tmp_path / "fdi.toml")] + (["--arith", "q31"] if "fixedpoint" in config else [])
    assert tvcfdi(argv) == code
    err = capsys.readouterr().err
    assert "Traceback" not in err and all(w in err for w in words), err
    assert not (tmp_path / "c").exists()


def test_an_out_that_cannot_be_written_exits_2(capsys):
    code = tvcfdi(["generate", "--model", str(ROOT / "examples" / "models" / "unstable_tf.toml"),
                   "--spec", "[[1,0],[0,1]]", "--out", "/proc/tvcfdi-out", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "cannot write beside it" in err and "Traceback" not in err


def test_rate_on_the_command_line_and_sensor_noise_on_an_output(tmp_path):
    """--rate is the target's loop rate; [simulation].noise_sigma.<output> (refused
    before) adds white noise to that reading, and the threshold of the residual
    that reads it rises above the one that does not."""
    cfg = tmp_path / "fdi.toml"
    cfg.write_text("[simulation.noise_sigma]\ny1 = 0.01\n")
    out = tmp_path / "c"
    assert tvcfdi(["generate", "--model", str(ROOT / "examples" / "models" / "unstable_tf.toml"), "--spec",
                   "[[1,0],[0,1]]", "--rate", "200", "--config", str(cfg), "--out", str(out), "--quiet"]) == 0
    report = (out / "report.md").read_text()
    assert "200 Hz (--rate)" in report and "noise sigma: y1 0.01" in report
    design = json.loads((out / "design.json").read_text())
    assert design["sample_rate_hz"] == 200
    least = {m[1]: float(m[2]) for m in re.finditer(r"^\| (r_f\d) \| ([^ |]+) \| fault-free peak", report, re.M)}
    assert least["r_f1"] > 5 * least["r_f2"], least
