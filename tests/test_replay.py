"""``tvcfdi replay``: a log from the twin -> the generated C -> Parquet that
equals the reference evaluation bit for bit (float32 and q31), the campaign
metrics of an annotated log, any ``tvcfdi generate`` output, and bad input
refused with exit 2 and nothing written."""
import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

import sim_harness as sh
from codegen.apps.fly_safe import fly_safe_design
from codegen.config import load_config
from codegen.discrete.qformats import design_fixed
from sim_harness.verify.fixed_reference import fixed_threshold_traces, run_fixed
from sim_harness.verify.reference import firmware_inputs, run_float32, threshold_traces
from tvcfdi.campaign.metrics import bank_views, evaluate_run
from tvcfdi.main import main
from tvcfdi.replay import annotated_faults

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "ps_unit_then_sensor1.toml"


@pytest.fixture(scope="module")
def faulty_log(tmp_path_factory):
    """12 s of the sine sweep with the Fig. 16 faults moved into the run (f1_PS at 4 s, f2_PS at 8 s)."""
    scen = {"fault": [
        {"axis": "pitch", "signal": "power_unit", "type": "bias", "magnitude": 3.0, "start_s": 4.0, "label": "f1_PS"},
        {"axis": "pitch", "signal": "i_meas_1", "type": "bias", "magnitude": 3.0, "start_s": 8.0, "label": "f2_PS"}]}
    log = sh.simulate(experiment="sine", scenario=scen, duration=12.0, seed=5, progress=False)
    path = log.save(tmp_path_factory.mktemp("log") / "bench.parquet")
    return log, path


def _columns(path):
    table = pq.read_table(path)
    return {n: c.to_numpy() for n, c in zip(table.column_names, table.columns)}, table.schema


def test_replay_of_a_twin_log_equals_the_reference_bit_for_bit(tmp_path, faulty_log, capsys):
    log, path = faulty_log
    out = tmp_path / "replay"
    assert main(["replay", str(path), "--firmware", str(ROOT / "generated" / "fly_safe"), "--out", str(out),
                 "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "isolated: f1_PS" in text
    design = fly_safe_design(load_config(None))
    ref = run_float32(design, firmware_inputs(design, log))
    traces = threshold_traces(design, ref.signals)
    res, schema = _columns(out / "residuals.parquet")
    thr, _ = _columns(out / "thresholds.parquet")
    st, _ = _columns(out / "status.parquet")
    assert np.array_equal(res["time"], log.time[log["tick"]])
    for j, (axis, bank, name) in enumerate(design.residuals):
        key = f"{axis}.{name}"
        assert res[key].dtype == np.float32 and np.array_equal(res[key].view(np.uint32),
                                                               ref.residuals[:, j].view(np.uint32)), key
        assert np.array_equal(np.broadcast_to(traces[j], res[key].shape).astype(np.float32).view(np.uint32),
                              thr[key].view(np.uint32)), key
    assert schema.field("pitch.r1_PS").metadata[b"unit"] == b"A"
    for j, (axis, bank) in enumerate(design.banks):
        assert np.array_equal(st[f"{axis}.{bank}"], ref.status[:, j])
    verdicts = pq.read_table(out / "verdicts.parquet").to_pylist()
    iso = [v for v in verdicts if v["verdict"] == "isolated: f1_PS"]
    assert iso and 4.0 < iso[0]["start_s"] < 4.2 and iso[0]["axis"] == "pitch"
    # the campaign metrics of the annotated log, the same function on the same outputs
    metrics = json.loads((out / "metrics.json").read_text())
    expected = evaluate_run(bank_views(design), ref.residuals, ref.status, annotated_faults(log),
                            design.sample_time, design.settings.settle_samples, 1.0, 1.0, None, traces)
    assert metrics == json.loads(json.dumps(expected))
    assert metrics["faults"][0]["isolate_ms"] is not None
    figs = {p.name for p in (out / "figures").iterdir()}
    assert {"pitch_power_stage.png", "power_stage_pitch.png", "yaw_mechanical.png"} <= figs


def test_replay_of_the_q31_firmware_equals_the_bit_true_model(tmp_path, faulty_log):
    log, path = faulty_log
    out = tmp_path / "replay"
    assert main(["replay", str(path), "--firmware", str(ROOT / "generated" / "fly_safe_q31"), "--out", str(out),
                 "--no-progress", "--no-plots"]) == 0
    config = load_config(None)
    fixed = design_fixed(fly_safe_design(config), config)
    ref = run_fixed(fixed, fixed.codes(firmware_inputs(fixed.design, log)))
    res, _ = _columns(out / "residuals.parquet")
    st, _ = _columns(out / "status.parquet")
    thr, _ = _columns(out / "thresholds.parquet")
    scales = np.tile(fixed.residual_scales(), len(fixed.axes))
    traces = fixed_threshold_traces(fixed, ref.signals)
    for j, (axis, bank, name) in enumerate(fixed.design.residuals):
        assert np.array_equal(res[f"{axis}.{name}"], ref.residuals[:, j].astype(np.float64) * scales[j])
        assert np.array_equal(thr[f"{axis}.{name}"], np.broadcast_to(np.asarray(traces[j], np.float64) * scales[j],
                                                                      (len(thr["time"]),)))
    for j, (axis, bank) in enumerate(fixed.design.banks):
        assert np.array_equal(st[f"{axis}.{bank}"], ref.status[:, j])


def test_replay_of_a_tvcfdi_generate_output(tmp_path, capsys):
    """Any model's firmware: a bench CSV of its inputs at the model's rate (header line, no tick column)."""
    firmware = tmp_path / "fw"
    model = ROOT / "examples" / "models" / "unstable_tf.toml"
    spec = "[[1,0],[0,1]]"
    assert main(["generate", "--model", str(model), "--spec", spec, "--out", str(firmware), "--no-progress"]) == 0
    from tvcfdi.model_firmware import prepare_model
    design = prepare_model(model, [[1, 0], [0, 1]]).design()
    rng = np.random.default_rng(2)
    n = 2000
    x = rng.standard_normal((n, len(design.raw_inputs))) * 1e3
    names = [f"{a}.{r}" for a, r in design.raw_inputs]
    csv = tmp_path / "bench.csv"
    np.savetxt(csv, np.column_stack([np.arange(n) * design.sample_time, x]), delimiter=",",
               header=",".join(["time"] + names), comments="", fmt="%.17g")
    out = tmp_path / "replay"
    capsys.readouterr()
    assert main(["replay", str(csv), "--firmware", str(firmware), "--model", str(model), "--spec", spec,
                 "--out", str(out), "--no-progress"]) == 0
    ref = run_float32(design, x)
    res, _ = _columns(out / "residuals.parquet")
    for j, (axis, bank, name) in enumerate(design.residuals):
        assert np.array_equal(res[f"{axis}.{name}"].view(np.uint32), ref.residuals[:, j].view(np.uint32))
    assert not (out / "metrics.json").exists()          # no annotations, no metrics
    assert (out / "figures" / f"{design.axes[0].name}_bank.png").exists()
    # the same firmware without --model: its design.json is not Fly Safe's, refused naming it
    assert main(["replay", str(csv), "--firmware", str(firmware), "--out", str(tmp_path / "r2"),
                 "--no-progress"]) == 2
    assert "design.json: digest" in capsys.readouterr().err and not (tmp_path / "r2").exists()


def test_replay_takes_a_log_twice_the_fdi_rate_and_refuses_other_rates(tmp_path, faulty_log, capsys):
    log, _ = faulty_log
    design = fly_safe_design(load_config(None))
    cols = {"time": log.time[:4000]}
    for axis, name in design.raw_inputs:
        col = f"{axis}.{ {'i_ref': 'i_ref_raw', 'i_meas_1': 'i_meas_1_raw', 'i_meas_2': 'i_meas_2_raw', 'beta': 'beta_raw', 'y_a': 'y_a_raw'}.get(name, name)}"
        cols[col] = log[col][:4000]
    bench = sh.SimLog(cols, {})
    path = bench.save(tmp_path / "fast.parquet")           # 2 kHz rows, no tick column: every second row
    out = tmp_path / "r"
    assert main(["replay", str(path), "--firmware", str(ROOT / "generated" / "fly_safe"), "--out", str(out),
                 "--no-progress", "--no-plots"]) == 0
    res, _ = _columns(out / "residuals.parquet")
    ref = run_float32(design, firmware_inputs(design, log)[:2000])
    assert np.array_equal(res["pitch.r1_PS"].view(np.uint32), ref.residuals[:, 0].view(np.uint32))
    slow = sh.SimLog({k: v[::3] for k, v in cols.items()}, {})
    path = slow.save(tmp_path / "slow.parquet")
    assert main(["replay", str(path), "--firmware", str(ROOT / "generated" / "fly_safe"),
                 "--out", str(tmp_path / "r3"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "slow.parquet: time: rows every 0.0015 s" in err and not (tmp_path / "r3").exists()


@pytest.mark.parametrize("case, needle", [
    ("missing column", "column pitch.i_meas_1_raw"),
    ("foreign out", "was not generated by tvc-fdi"),
    ("not firmware", "no design.json"),
    ("arith", "--arith q31"),
])
def test_bad_replay_input_exits_2_and_writes_nothing(tmp_path, faulty_log, capsys, case, needle):
    _, path = faulty_log
    firmware = ROOT / "generated" / "fly_safe"
    out = tmp_path / "out"
    extra = []
    if case == "missing column":
        path = sh.SimLog({"time": np.arange(10) * 1e-3, "pitch.theta": np.zeros(10)}, {}).save(tmp_path / "x.parquet")
    elif case == "foreign out":
        out.mkdir()
        (out / "notes.txt").write_text("mine")
    elif case == "not firmware":
        firmware = tmp_path
    else:
        extra = ["--arith", "q31"]
    code = main(["replay", str(path), "--firmware", str(firmware), "--out", str(out), "--no-progress", *extra])
    assert code == 2 and needle in capsys.readouterr().err
    assert not out.exists() or sorted(p.name for p in out.iterdir()) == (["notes.txt"] if case == "foreign out" else [])


def test_replay_of_a_can_log_checks_the_devices_recorded_outputs(tmp_path, faulty_log, capsys):
    """A bus logger's BLF (python-can's writer, frames encoded by cantools through the
    generated DBC): the inputs are replayed, the device's output frames compared bit for bit."""
    import can

    from tvcfdi.logs.can import frame_codec

    log, _ = faulty_log
    design = fly_safe_design(load_config(None))
    codec = frame_codec()
    spec = codec.spec
    n = 1500
    x = firmware_inputs(design, log)[4000:4000 + n].astype(np.float32)
    ref = run_float32(design, x)
    n_in, n_res, n_st = len(spec.inputs), len(spec.residuals), len(spec.banks)
    counters = {}

    def counter(fid):
        counters[fid] = (counters.get(fid, -1) + 1) & 0xF
        return counters[fid]

    def write(path, tamper=None):
        with can.BLFWriter(str(path)) as w:
            for k in range(n):
                for a in range(spec.n_axes):
                    for fid, data in codec.encode_values("input", a, True, k, x[k, a * n_in:(a + 1) * n_in], counter):
                        w.on_message_received(can.Message(timestamp=1e-3 * k, arbitration_id=fid, data=data,
                                                          is_fd=True, is_extended_id=False))
                for a in range(spec.n_axes):
                    vals = list(ref.residuals[k, a * n_res:(a + 1) * n_res]) + list(ref.status[k, a * n_st:(a + 1) * n_st])
                    if tamper == k and a == 0:
                        vals[0] = float(np.nextafter(np.float32(vals[0]), np.float32(1)))
                    for fid, data in codec.encode_values("output", a, True, k, vals, counter):
                        w.on_message_received(can.Message(timestamp=1e-3 * k + 5e-4, arbitration_id=fid, data=data,
                                                          is_fd=True, is_extended_id=False))

    firmware = str(ROOT / "generated" / "fly_safe")
    write(tmp_path / "bus.blf")
    capsys.readouterr()
    assert main(["replay", str(tmp_path / "bus.blf"), "--firmware", firmware, "--out", str(tmp_path / "r"),
                 "--no-progress", "--no-plots"]) == 0
    assert "recorded outputs: bit-identical to the replay" in capsys.readouterr().out
    res, _ = _columns(tmp_path / "r" / "residuals.parquet")
    assert np.array_equal(res["yaw.r2_MA"].view(np.uint32), ref.residuals[:, 7].view(np.uint32))
    write(tmp_path / "bad.blf", tamper=700)        # one residual one ulp off at sample 700
    assert main(["replay", str(tmp_path / "bad.blf"), "--firmware", firmware, "--out", str(tmp_path / "r2"),
                 "--no-progress", "--no-plots"]) == 1
    assert "DIFFER from the replay (first at 0.7000 s)" in capsys.readouterr().out
