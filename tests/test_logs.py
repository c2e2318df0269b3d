"""Log readers (tvcfdi.logs): every format from files its own library wrote
(pyarrow, asammdf's MDF writer, python-can's BLFWriter/ASCWriter with
cantools-encoded frames), a bench CSV with a header line, a mapping file;
bad input names the file and the field, line or column."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

import sim_harness as sh
from codegen.config import load_config
from sim_harness.sim.errors import LogError
from tvcfdi.logs import READERS, read_log, reader_for
from tvcfdi.logs.can import frame_codec
from tvcfdi.main import main

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def twin_log():
    return sh.simulate(experiment="sine", duration=0.2, seed=3, progress=False)


def test_parquet_is_native_with_units_and_descriptions(tmp_path, twin_log):
    import pyarrow.parquet as pq

    path = twin_log.save(tmp_path / "run.parquet")
    schema = pq.read_schema(path)
    field = schema.field("pitch.i_meas_1")
    assert field.metadata[b"unit"] == b"A" and b"current sensor" in field.metadata[b"description"]
    assert schema.field("pitch.counts").type == "int64" and schema.field("tick").type == "bool"
    assert json.loads(schema.metadata[b"tvcfdi.log"])["meta"]["seed"] == 3
    back = read_log(path)
    assert back.meta == twin_log.meta
    assert all(np.array_equal(back[c], twin_log[c]) and back[c].dtype == twin_log[c].dtype for c in twin_log.keys())


def test_npz_and_the_twins_csv_stay_readable(tmp_path, twin_log):
    for suffix in (".npz", ".csv"):
        back = read_log(twin_log.save(tmp_path / f"run{suffix}"))
        assert np.allclose(back["pitch.i_meas_1"], twin_log["pitch.i_meas_1"], rtol=1e-8)
        assert back.meta == twin_log.meta


def test_the_teensy_sd_log_is_read_by_its_suffix(tmp_path, twin_log):
    """The sketch's SD log (the twin's writer, checked against the C writer in
    test_sketch.py) comes back through read_log: the raw readings in their
    float32 record fields, the counts and switches exactly."""
    from tvcfdi.sd_log import write_twin_sd_log

    path = write_twin_sd_log(tmp_path / "FDI00000.BIN", twin_log, load_config())
    assert reader_for(path).name == "teensy"
    back = read_log(path)
    assert back.meta["format"] == "teensy-sd" and back.time.size == twin_log.time.size
    for axis in ("pitch", "yaw"):
        assert np.array_equal(back[f"{axis}.counts"], twin_log[f"{axis}.counts"])
        assert np.array_equal(back[f"{axis}.limit_pos"], twin_log[f"{axis}.limit_pos"])
        raw = twin_log[f"{axis}.i_meas_1_raw"]
        assert np.array_equal(back[f"{axis}.i_meas_1_raw"], raw.astype(np.float32).astype(np.float64))
    with pytest.raises(LogError, match="no mapping applies"):
        read_log(path, mapping=object())


def test_a_bench_csv_with_its_header_on_line_one(tmp_path):
    path = tmp_path / "bench.csv"
    path.write_text("time,pitch.i_cmd,pitch.counts\n0,0.1,3\n0.0005,0.2,4\n")
    log = read_log(path)
    assert list(log.keys()) == ["time", "pitch.i_cmd", "pitch.counts"]
    assert log["pitch.counts"].dtype == np.int64 and log["pitch.i_cmd"][1] == 0.2


def test_a_mapping_renames_and_converts_a_benchs_columns(tmp_path):
    path = tmp_path / "bench.csv"
    path.write_text("t_ms,I1 [mA],enc_deg,pot_V,other\n0,1000,180,1.0,7\n0.5,-500,90,2.0,7\n")
    mapping = tmp_path / "map.toml"
    mapping.write_text('[time]\ncolumn = "t_ms"\nunit = "ms"\n[meta]\nexperiment = "ident_current_loop"\n'
                       '[columns]\n"I1 [mA]" = { signal = "pitch.i_meas_1_raw", unit = "mA" }\n'
                       '"enc_deg" = { signal = "pitch.theta", unit = "deg" }\n'
                       '"pot_V" = { signal = "pitch.y_a_raw", gain = 0.008, offset = -0.001 }\n')
    log = read_log(path, mapping=mapping)
    assert list(log.keys()) == ["time", "pitch.i_meas_1_raw", "pitch.theta", "pitch.y_a_raw"]
    assert log.time.tolist() == [0.0, 0.0005]
    assert log["pitch.i_meas_1_raw"].tolist() == [1.0, -0.5]
    assert log["pitch.theta"] == pytest.approx([math.pi, math.pi / 2])
    assert log["pitch.y_a_raw"] == pytest.approx([0.007, 0.015])
    assert log.meta["experiment"] == "ident_current_loop" and log.axes == ("pitch",)


@pytest.mark.parametrize("text, field", [
    ('[columns]\n"I1" = { signal = "pitch.i_meas_1_raw", unit = "deg" }\n', "columns.'I1'.unit"),
    ('[columns]\n"I1" = { signal = "pitch.i_meas_1_raw", unit = "furlong" }\n', "columns.'I1'.unit"),
    ('[columns]\n"I1" = { signal = "i_meas_1_raw" }\n', "columns.'I1'.signal"),
    ('[columns]\n"I1" = { signal = "pitch.i_meas_1_raw", gian = 2 }\n', "columns.'I1'.gian"),
    ('[colums]\n', "colums"),
    ('[columns]\n"nope" = { signal = "pitch.i_meas_1_raw" }\n', "column 'nope'"),
    ('[columns\n', "<syntax>"),
])
def test_a_bad_mapping_names_the_file_and_the_key(tmp_path, text, field):
    path = tmp_path / "bench.csv"
    path.write_text("time,I1\n0,1\n")
    mapping = tmp_path / "map.toml"
    mapping.write_text(text)
    with pytest.raises(LogError) as err:
        read_log(path, mapping=mapping)
    assert field in str(err.value) and ("map.toml" in str(err.value) or "bench.csv" in str(err.value))


@pytest.mark.parametrize("text, where", [
    ("time,a\n0,1\n0.1,x\n", "line 3, column a"),
    ("time,a\n0,1\n0.1\n", "line 3"),
    ("# comment\ntime,a\n", "<data>"),
    ("# comment\n\ntime,a\n", "line 2"),
    ("time,time\n0,1\n", "line 1"),
])
def test_a_bad_csv_names_line_and_column(tmp_path, text, where):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(LogError, match="bad.csv") as err:
        read_log(path)
    assert where in str(err.value)


def test_a_bad_parquet_is_refused_naming_the_file(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = tmp_path / "x.parquet"
    path.write_bytes(b"PAR1 not really")
    with pytest.raises(LogError, match="x.parquet: <file>"):
        read_log(path)
    pq.write_table(pa.table({"time": [0.0, 1.0], "label": ["a", "b"]}), path)
    with pytest.raises(LogError, match="column label"):
        read_log(path)
    pq.write_table(pa.table({"time": pa.array([0.0, None])}), path)
    with pytest.raises(LogError, match="column time, row 1"):
        read_log(path)


def test_mdf4_written_by_asammdf(tmp_path):
    from asammdf import MDF, Signal

    t = np.arange(0, 0.1, 0.0005)
    slow = np.arange(0, 0.1, 0.01)
    mdf = MDF(version="4.10")
    mdf.append([Signal(1000 * np.sin(t), t, name="I1", unit="mA"),
                Signal(np.degrees(t), t, name="pitch.theta", unit="deg")])
    mdf.append([Signal(np.arange(slow.size, dtype=float), slow, name="beta_slow", unit="mrad")])
    path = tmp_path / "daq.mf4"
    mdf.save(path, overwrite=True)
    log = read_log(path)                      # channel names and units as the file states them
    assert log.meta["format"] == "mdf4" and log.time.size == t.size
    assert log["pitch.theta"] == pytest.approx(t)
    assert log["beta_slow"][[0, 19, 20, 21]] == pytest.approx([0.0, 0.0, 1e-3, 1e-3])   # hold, mrad -> rad
    mapping = tmp_path / "map.toml"
    mapping.write_text('[columns]\n"I1" = { signal = "pitch.i_meas_1_raw" }\n'
                       '"beta_slow" = { signal = "pitch.beta_raw" }\n')
    mapped = read_log(path, mapping=mapping)   # no unit in the mapping: the channel's own
    assert mapped["pitch.i_meas_1_raw"] == pytest.approx(np.sin(t))
    assert mapped["pitch.beta_raw"][-1] == pytest.approx(9e-3)
    mapping.write_text('[columns]\n"I2" = { signal = "pitch.i_meas_2_raw" }\n')
    with pytest.raises(LogError, match="daq.mf4: channel 'I2'"):
        read_log(path, mapping=mapping)
    (tmp_path / "bad.mf4").write_bytes(b"MDF     4.10    garbage")
    with pytest.raises(LogError, match="bad.mf4: <file>"):
        read_log(tmp_path / "bad.mf4")


def _can_frames(codec, fd, n, outputs=True):
    """python-can Messages of n samples: every axis's inputs (and outputs), cantools-encoded."""
    import can

    spec = codec.spec
    counters = {}

    def counter(fid):
        counters[fid] = (counters.get(fid, -1) + 1) & 0xF
        return counters[fid]

    rng = np.random.default_rng(1)
    inputs = rng.standard_normal((n, spec.n_axes, len(spec.inputs))).astype(np.float32)
    frames = []
    for k in range(n):
        for a in range(spec.n_axes):
            for fid, data in codec.encode_values("input", a, fd, 65530 + k, inputs[k, a], counter):
                frames.append(can.Message(timestamp=100.0 + 1e-3 * k + 1e-5 * a, arbitration_id=fid, data=data,
                                          is_fd=fd, is_extended_id=False))
            if outputs:
                vals = list(inputs[k, a][:len(spec.residuals)]) + [k] * len(spec.banks)
                for fid, data in codec.encode_values("output", a, fd, 65530 + k, vals, counter):
                    frames.append(can.Message(timestamp=100.0005 + 1e-3 * k, arbitration_id=fid, data=data,
                                              is_fd=fd, is_extended_id=False))
    return inputs, frames


@pytest.mark.parametrize("fmt, fd", [("blf", True), ("blf", False), ("asc", True), ("asc", False)])
def test_can_logs_written_by_python_can(tmp_path, fmt, fd):
    import can

    codec = frame_codec()
    spec = codec.spec
    inputs, frames = _can_frames(codec, fd, 12)
    i = next(j for j, m in enumerate(frames) if codec.by_id[m.arbitration_id].kind == "input"
             and m.timestamp > 100.0009)   # sample 1's first input frame, a broken CRC: its sample is left out
    bad = frames[i]
    frames[i] = can.Message(timestamp=bad.timestamp, arbitration_id=bad.arbitration_id, is_fd=fd,
                            data=bytes([bad.data[0] ^ 0xFF]) + bytes(bad.data[1:]), is_extended_id=False)
    frames.insert(3, can.Message(timestamp=100.0001, arbitration_id=0x7FF, data=b"\x01\x02", is_extended_id=False))
    path = tmp_path / f"bus.{fmt}"
    writer = can.BLFWriter(str(path)) if fmt == "blf" else can.ASCWriter(str(path))
    for m in frames:
        writer.on_message_received(m)
    writer.stop()
    with pytest.warns(UserWarning, match="1 frames rejected"):
        log = read_log(path)
    kept = [k for k in range(12) if k != _sample_of(frames, bad)]
    assert log.meta["can"]["incomplete_samples"] == 1 and log.meta["can"]["skipped"] == 1
    for a, axis in enumerate(spec.axes):
        assert log[f"{axis}.i_meas_1_raw"].tolist() == inputs[kept, a, 0].tolist()   # float32 exact
        assert log[f"{axis}.theta"].tolist() == inputs[kept, a, spec.inputs.index("theta")].tolist()
        assert log[f"{axis}.status_{spec.banks[0]}"].tolist() == kept
    assert log.time[0] == 0.0 and np.diff(log.time).min() > 0   # unwrapped across 65535 -> 0


def _sample_of(frames, bad):
    """Index (0..) of the sample the corrupted frame belonged to."""
    return int(round((bad.timestamp - 100.0) / 1e-3))


def test_a_can_log_with_a_foreign_dbc_is_refused(tmp_path):
    dbc = tmp_path / "other.dbc"
    dbc.write_text('VERSION ""\n\nBS_:\n\nBU_: A\n\nBO_ 256 X: 8 A\n SG_ s : 0|8@1+ (1,0) [0|255] "" A\n')
    with pytest.raises(LogError, match="other.dbc: message 0x"):
        frame_codec(dbc=dbc)


def test_the_registry_picks_by_suffix_and_refuses_unknown_ones(tmp_path):
    assert reader_for("a.mf4").name == "mdf4" and reader_for("a.BLF").name == "blf"
    assert set(READERS) >= {"parquet", "csv", "npz", "mdf4", "blf", "asc"}
    with pytest.raises(LogError, match="give --format"):
        reader_for(tmp_path / "x.xlsx")


def test_identify_reads_a_bench_csv_with_a_header_line(tmp_path, capsys):
    """Issue 25: `tvcfdi identify bench.csv` with the header on line 1 no longer says missing column 'time'."""
    log = sh.simulate(experiment="sine", duration=0.3, progress=False)
    names = ["time", "pitch.i_cmd", "pitch.i_meas_1"]
    path = tmp_path / "bench.csv"
    np.savetxt(path, np.column_stack([log[n] for n in names]), delimiter=",", header=",".join(names), comments="")
    code = main(["identify", str(path), "--out", str(tmp_path / "p.toml"), "--no-report", "--no-progress"])
    err = capsys.readouterr().err
    assert "missing column 'time'" not in err
    assert code in (0, 2) and (code == 0 or "bench.csv" in err)


@pytest.mark.parametrize("argv, needle", [
    (["--format", "mdf4"], "x.csv: <file>"),
    (["--mapping", "MAP"], "map.toml: columns"),
])
def test_bad_logs_exit_2_naming_the_file(tmp_path, capsys, argv, needle):
    path = tmp_path / "x.csv"
    path.write_text("time,a\n0,1\n")
    (tmp_path / "map.toml").write_text("[columns]\n")
    argv = [str(tmp_path / "map.toml") if a == "MAP" else a for a in argv]
    out = tmp_path / "p.toml"
    assert main(["identify", str(path), "--out", str(out), "--no-progress", *argv]) == 2
    assert needle in capsys.readouterr().err and not out.exists()
