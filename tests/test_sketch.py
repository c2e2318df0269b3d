"""The Teensy bench sketch (generated/fly_safe/sketch/fly_safe, docs/sketch.md)
against the stand-ins of tests/stubs/teensy: it compiles and links for the
Cortex-M7, and the same sketch compiled on the host and run for a few
simulated seconds on the twin's readings writes an SD log that the Python
reader reads back, with the FDI outputs bit-identical to the float32
reference on the logged readings, the fault port's commands in force from the
record they name, and the 3 A power-unit fault isolated."""
import shutil
import subprocess
from functools import lru_cache

import numpy as np
import pytest

import sim_harness as sh
import teensy_standin as ts
from codegen.apps.fly_safe import fly_safe_design, fly_safe_wiring
from codegen.c.build import ROOT
from codegen.config import load_config
from codegen.discrete.evaluation import ISOLATED, status_field
from sim_harness.sim.errors import LogError
from sim_harness.sim.sdlog import Field, read_header, read_sd_log, write_sd_log
from sim_harness.verify.reference import firmware_inputs, run_float32
from sim_harness.verify.transports.auth import key_header, load_key
from sim_harness.verify.transports.faultport import command_line, parse_reply

SKETCH = ROOT / "generated" / "fly_safe" / "sketch" / "fly_safe"
ARM = shutil.which("arm-none-eabi-gcc") and shutil.which("arm-none-eabi-g++")
AXES = ("pitch", "yaw")
SECONDS = 3.0


@lru_cache(maxsize=None)
def design():
    cfg = load_config()
    return cfg, fly_safe_design(cfg), fly_safe_wiring(cfg)


@pytest.fixture(scope="module")
def key(tmp_path_factory):
    path = tmp_path_factory.mktemp("key") / "tvcfdi_key.h"
    path.write_text(key_header(load_key()))
    path.chmod(0o600)
    return path


def test_sketch_folder_holds_only_target_sources():
    """Arduino builds every .c/.cpp of the folder: no host main(), the .ino named as the folder."""
    assert (SKETCH / "fly_safe.ino").is_file()
    for f in SKETCH.iterdir():
        assert f.suffix in (".ino", ".c", ".h", ".cpp"), f
        if f.suffix in (".c", ".cpp", ".ino"):
            assert "int main(" not in f.read_text(), f
    assert not (ROOT / "generated" / "fly_safe" / "fly_safe.ino").exists()


@pytest.mark.skipif(not ARM, reason="arm-none-eabi-gcc/g++ not installed (.ci/run installs them)")
def test_sketch_compiles_and_links_for_cortex_m7(tmp_path, key):
    elf = ts.build(SKETCH, tmp_path, key, target="m7")
    syms = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True, check=True).stdout
    for name in ("setup", "loop", "fdi_fly_safe_step", "tf_node_telemetry", "tf_sdlog_push", "tf_faults_apply",
                 "tf_auth_check", "tf_persist_load", "tf_persist_store"):     # the node's EEPROM store
        assert f" {name}" in syms or f"{name}v" in syms, name
    head = subprocess.run(["arm-none-eabi-readelf", "-A", str(elf)], capture_output=True, text=True).stdout
    assert "Cortex-M7" in head or "7E-M" in head, head
    assert "VFPv5" in head or "FPv5" in head, head


@pytest.fixture(scope="module")
def host_run(tmp_path_factory, key):
    """The host sketch run for SECONDS on the twin's sine, with fault-port
    commands: a 3 A power-unit bias at 1 s, a refused line, a clear at 2.6 s."""
    cfg, d, wiring = design()
    w = tmp_path_factory.mktemp("sketch-run")
    prog = ts.build(SKETCH, w / "build", key)
    log = sh.simulate(experiment="sine", duration=SECONDS, seed=3, progress=False)
    ts.bench_stimulus(log, wiring, AXES, w / "stimulus.bin")
    ts.write_script(w / "imu.txt", ts.imu_script(log, wiring, AXES))
    ts.write_script(w / "fault.txt", [(1.0, command_line("BIAS pitch power_unit 3.0").decode().strip()),
                                      (1.5, "BIAS pitch y_a 1*00"),
                                      (2.6, command_line("CLEAR").decode().strip())])
    sd = w / "sd"
    sd.mkdir()
    run = subprocess.run([str(prog), "--seconds", str(SECONDS), "--stimulus", str(w / "stimulus.bin"), "--sd", str(sd),
                          "--fault-in", str(w / "fault.txt"), "--fault-out", str(w / "fault_out.txt"),
                          "--imu-in", str(w / "imu.txt")], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    files = sorted(sd.iterdir())
    assert [f.name for f in files] == ["FDI00000.BIN"]
    replies = [parse_reply(line) for line in (w / "fault_out.txt").read_text().splitlines()]
    sd_log = read_sd_log(files[0])
    sd_log.meta["file"] = files[0]
    return d, wiring, log, sd_log, replies


def test_sd_log_header_and_records(host_run):
    d, _, _, sd, _ = host_run
    meta = sd.meta
    assert meta["digest"] == d.digest and meta["axes"] == list(AXES)
    assert meta["log_period_s"] == pytest.approx(500e-6) and meta["sample_period_s"] == pytest.approx(1e-3)
    info = meta["sd_log"]
    assert info["bad_records"] == 0 and info["gaps"] == 0 and info["missing_records"] == 0
    # everything but what was still in the RAM ring (less than one SD write) reached the card
    assert SECONDS / 500e-6 - len(sd) < 4096 / 200 + 1
    assert np.array_equal(sd["seq"], np.arange(len(sd)))
    assert np.array_equal(sd["tick"], np.arange(len(sd)) % 2 == 0)
    assert np.array_equal(np.diff(sd["t_us"]), np.full(len(sd) - 1, 500))


def test_sd_log_readings_are_the_converted_bench_readings(host_run):
    """Each analog reading is its ADC code times the wiring's scale plus its
    offset (float32), the encoder angle counts x 2 pi / cpr, the IMU value
    the last line received: the twin's values through the bench's wiring."""
    _, wiring, log, sd, _ = host_run
    n = len(sd)
    rd = wiring.readings["i_meas_2"]
    code = np.clip(np.rint((log["yaw.i_meas_2_raw"][:n] - rd.offset) / rd.scale), 0, (1 << wiring.adc_bits) - 1)
    want = (code.astype(np.float32) * np.float32(rd.scale)) + np.float32(rd.offset)
    assert np.array_equal(sd["yaw.i_meas_2_raw"].astype(np.float32), want)
    enc = wiring.readings["theta"]
    assert np.array_equal(sd["pitch.counts"], log["pitch.counts"][:n])
    assert np.array_equal(sd["pitch.theta"].astype(np.float32),
                          log["pitch.counts"][:n].astype(np.float32) * np.float32(enc.scale))
    beta = sd["pitch.beta_raw"].astype(np.float32)
    assert np.isnan(beta[0])                                   # no IMU line yet: invalid, not 0
    # a line sent at row j's time is parsed by loop() after the interrupt before it: in force at row j
    assert np.array_equal(beta[1:], log["pitch.beta_raw"][1:n].astype(np.float32))


def test_sd_log_fdi_outputs_equal_the_float32_reference(host_run):
    """The residuals and status words logged on the FDI's records are bit for
    bit the float32 reference run on the readings logged beside them."""
    d, _, _, sd, _ = host_run
    ref = run_float32(d, firmware_inputs(d, sd))
    tick = sd["tick"]
    res = np.column_stack([sd[f"{a}.{r}"][tick] for a, _, r in d.residuals]).astype(np.float32)
    st = np.column_stack([sd[f"{a}.status_{b}"][tick] for a, b in d.banks]).astype(np.uint32)
    assert np.array_equal(res.view(np.uint32), ref.residuals.view(np.uint32))
    assert np.array_equal(st, ref.status)


def test_fault_port_commands_take_effect_at_the_record_they_name(host_run):
    _, _, _, sd, replies = host_run
    ok_bias, refused, ok_clear = replies
    assert ok_bias.ok and ok_bias.active == 1 and not refused.ok and "checksum" in refused.text
    assert ok_clear.ok and ok_clear.active == 0
    dev = sd["pitch.fault.power_unit"]
    on = np.flatnonzero(dev)
    assert on[0] == ok_bias.seq and on[-1] == ok_clear.seq - 1 and np.all(dev[on] == 3.0)
    assert not np.any(sd["pitch.fault.y_a"]) and not np.any(sd["yaw.fault.power_unit"])
    # the demand reading the FDI took is the healthy one + 3 A (float32), nothing else altered
    assert np.all(sd["pitch.i_ref_raw"][on].astype(np.float32)
                  == (sd["pitch.i_ref_raw"][on] - 3.0).astype(np.float32) + np.float32(3.0))


def test_power_unit_fault_is_isolated_on_the_sketch(host_run):
    d, _, _, sd, replies = host_run
    word = sd["pitch.status_power_stage"][sd["tick"]].astype(np.uint32)
    t = sd.time[sd["tick"]]
    state = status_field(word, "state")
    fault = status_field(word, "fault")
    f1 = [b for b in d.axes[0].banks if b.name == "power_stage"][0].logic.faults.index("f1_PS")
    during = (t > 1.3) & (t < 2.6)
    assert np.mean((state[during] == ISOLATED) & (fault[during] == f1)) > 0.9
    assert not np.any(state[(t > 0.5) & (t < 1.0)] == ISOLATED)


def test_twin_writer_and_reader_agree(tmp_path):
    """write_sd_log (the twin's writer) -> read_sd_log gives back every column,
    float32 values exact, counts and flags by type, scaled integers in SI."""
    log = sh.simulate(experiment="step", duration=0.2, seed=1, progress=False)
    fields = [Field("pitch.i_meas_1_raw", "A", "f32"), Field("pitch.counts", "count", "i32"),
              Field("pitch.limit_pos", "bool", "u8"), Field("pitch.y_a_code", "m", "i32", 1e-5, -0.032)]
    cols = {"pitch.i_meas_1_raw": log["pitch.i_meas_1_raw"], "pitch.counts": log["pitch.counts"],
            "pitch.limit_pos": log["pitch.limit_pos"], "pitch.y_a_code": log["pitch.y_a_raw"]}
    path = write_sd_log(tmp_path / "twin.bin", cols, fields, 500, 2, name="fly_safe", digest="ab" * 32,
                        axes=("pitch",))
    back = read_sd_log(path)
    assert np.array_equal(back["pitch.i_meas_1_raw"], log["pitch.i_meas_1_raw"].astype(np.float32))
    assert back["pitch.counts"].dtype == np.int64 and np.array_equal(back["pitch.counts"], log["pitch.counts"])
    assert back["pitch.limit_pos"].dtype == bool
    assert np.max(np.abs(back["pitch.y_a_code"] - log["pitch.y_a_raw"])) <= 0.5e-5 + 1e-12
    assert np.allclose(back.time, log.time) and np.array_equal(back["tick"], log["tick"])


def test_reader_skips_torn_records_and_refuses_what_is_not_a_log(tmp_path):
    fields = [Field("x.v", "A", "f32")]
    path = write_sd_log(tmp_path / "a.bin", {"x.v": np.arange(10.0)}, fields, 500, 1)
    data = bytearray(path.read_bytes())
    header = len(data) - 10 * 20
    data[header + 3 * 20 + 14] ^= 0xFF                 # a torn value in record 3
    torn = tmp_path / "torn.bin"
    torn.write_bytes(bytes(data) + b"\xa5\x5a\x00")    # and a partial record at the end
    log = read_sd_log(torn)
    assert list(log["seq"]) == [0, 1, 2, 4, 5, 6, 7, 8, 9]
    assert log.meta["sd_log"] == dict(log.meta["sd_log"], bad_records=1, trailing_bytes=3, gaps=1,
                                      missing_records=1)
    bad = tmp_path / "bad.bin"
    bad.write_bytes(b"NOTALOG!" + bytes(600))
    with pytest.raises(LogError, match="magic"):
        read_sd_log(bad)
    head = bytearray(path.read_bytes())
    head[100] ^= 1
    bad.write_bytes(bytes(head))
    with pytest.raises(LogError, match="header.crc"):
        read_sd_log(bad)
    bad.write_bytes(bytes(path.read_bytes())[:header])
    with pytest.raises(LogError, match="no valid record"):
        read_sd_log(bad)


def test_simulate_writes_the_sketch_format(host_run, tmp_path):
    """``tvcfdi simulate --format teensy``: the twin's run in the SD format,
    with the same field table as the file the C wrote, its FDI fields the
    float32 reference's and the scenario's fault in its fault channel."""
    from tvcfdi.main import main
    d, _, _, c_log, _ = host_run
    rc = main(["simulate", "--scenario", str(ROOT / "scenarios" / "ps_unit_then_sensor1.toml"), "--duration", "11",
               "--format", "teensy", "--no-plots", "--no-progress", "--out", str(tmp_path), "--name", "twin"])
    assert rc == 0
    twin = tmp_path / "twin.bin"
    assert read_header(twin.read_bytes()).fields == read_header(c_log.meta["file"].read_bytes()).fields
    sd = read_sd_log(twin)
    assert len(sd) == 22000 and sd.meta["sd_log"]["bad_records"] == 0 and sd.meta["digest"] == d.digest
    ref = run_float32(d, firmware_inputs(d, sd))
    tick = sd["tick"]
    res = np.column_stack([sd[f"{a}.{r}"][tick] for a, _, r in d.residuals]).astype(np.float32)
    assert np.array_equal(res.view(np.uint32), ref.residuals.view(np.uint32))
    f1 = sd["pitch.fault.power_unit"]
    assert np.all(f1[sd.time >= 10.0] == 3.0) and not np.any(f1[sd.time < 10.0])
    assert not np.any(sd["pitch.fault.i_meas_1"])     # its fault starts at 20 s


def test_scenario_faults_as_fault_port_commands():
    """The bench PC's side: a scenario's faults as timed fault-port lines; a
    type the port does not hold is refused by name."""
    from sim_harness.sim.faults import load_scenario
    from sim_harness.verify.transports.faultport import checksum, scenario_commands
    cmds = scenario_commands(load_scenario(ROOT / "scenarios" / "ps_unit_then_sensor1.toml"))
    assert cmds == [(10.0, "BIAS pitch power_unit 3.0"), (20.0, "BIAS pitch i_meas_1 3.0")]
    assert command_line(cmds[0][1]) == f"BIAS pitch power_unit 3.0*{checksum(cmds[0][1])}\r\n".encode()
    with pytest.raises(ValueError, match="noise"):
        scenario_commands(load_scenario(ROOT / "scenarios" / "noise_faults.toml"))
    with pytest.raises(ValueError, match="checksum"):
        parse_reply("OK 1 1*00")
