"""Log contents, firmware signal chain, files and the documented format."""
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import butter, lfilter

import sim_harness as sh
from sim_harness.sim import filters
from sim_harness.sim.log import FIRMWARE_SIGNALS, SIGNALS

ROOT = Path(__file__).resolve().parent.parent
FAULTS = ROOT / "scenarios" / "ma_beta_then_ya.toml"


@pytest.fixture(scope="module")
def log():
    return sh.simulate(experiment="sine", scenario=FAULTS, duration=1.5, seed=2, progress=False,
                       overrides={"axes.pitch.bench.eta": 0.87})  # exercises overrides, same value


def test_biquads_match_butterworth():
    for fc in (25.0, 50.0):
        b, a = filters.lowpass_biquad(fc, 1 / math.sqrt(2), 1000.0)
        bs, as_ = butter(2, fc, fs=1000.0)
        np.testing.assert_allclose(b, bs, rtol=1e-12)
        np.testing.assert_allclose(a, as_, rtol=1e-12)
    c = filters.cmsis_coefficients(b, a)
    assert c[3] == -a[1] and c[4] == -a[2]


def test_firmware_chain_from_counts(log):
    """theta from integer counts; theta_dot_f = 25 Hz biquad of the count difference, at 1 kHz."""
    fw = log.firmware_view()
    dt = np.diff(fw["time"])
    np.testing.assert_allclose(dt, 1e-3, rtol=1e-9)
    counts = fw["pitch.counts"]
    assert counts.dtype.kind == "i"
    np.testing.assert_allclose(fw["pitch.theta"], counts * 2 * math.pi / 2000, rtol=1e-15)
    d = np.r_[0.0, np.diff(counts)] * (2 * math.pi / 2000) / 1e-3
    b, a = butter(2, 25.0, fs=1000.0)
    np.testing.assert_allclose(fw["pitch.theta_dot_f"], lfilter(b, a, d), atol=1e-9)
    b, a = butter(2, 50.0, fs=1000.0)
    for s in ("i_ref", "i_meas_1", "i_meas_2", "y_a"):
        np.testing.assert_allclose(fw[f"pitch.{s}"], lfilter(b, a, fw[f"pitch.{s}_raw"]), atol=1e-12)
    for axis in ("pitch", "yaw"):
        for s in FIRMWARE_SIGNALS:
            assert fw[f"{axis}.{s}"].shape == fw["time"].shape


def test_firmware_matrix_orders_columns(log):
    m = log.firmware_matrix("pitch", ["i_meas_1", "i_meas_2", "i_ref"])
    fw = log.firmware_view()
    assert m.shape == (fw["time"].size, 3)
    np.testing.assert_array_equal(m[:, 2], fw["pitch.i_ref"])
    with pytest.raises(KeyError, match="not in the firmware view"):
        log.firmware_matrix("pitch", ["i_true"])


def test_sensor_models_are_physical(log):
    t = log.time > 0.3
    y1, y2 = log["pitch.i_meas_1_raw"][t], log["pitch.i_meas_2_raw"][t]
    slope = np.polyfit(y1, y2, 1)[0]
    assert slope == pytest.approx(1.10, abs=0.01)                       # paper: +10 %
    assert np.std(y2 - 1.1 * y1) > 1.5 * np.std(y1 - log["pitch.i_true"][t])  # ... and more noise
    lsb = 48.0 / 4096
    assert np.allclose(np.rint(log["pitch.i_meas_1_raw"] / lsb) * lsb, log["pitch.i_meas_1_raw"])
    healthy = log.time < 1.0  # before nothing, the beta fault starts at 10 s: all healthy here
    err = np.degrees(log["pitch.beta"][healthy] - log["pitch.beta_true"][healthy])
    assert 0.0 < abs(err.mean()) < 0.3 and err.std() < 0.5             # IMU: offset, lag, noise
    ya = log["pitch.y_a_raw"] - log["pitch.stroke_true"]
    assert abs(ya.mean()) > 1e-4                                        # systematic pot bias (6.2)


def test_columns_and_units(log):
    for c in log.keys():
        if c in ("time", "tick"):
            continue
        axis, *rest = c.split(".")
        assert axis in ("pitch", "yaw"), c
        if rest[0] == "fault":
            assert rest[1] in sh.sim.faults.SIGNALS
        else:
            assert rest[0] in SIGNALS, c
        assert log.units()[c] != "", c
    assert "pitch.fault.beta" in log and "pitch.fault.y_a" in log
    assert log.time.size == 3000 and log["tick"].sum() == 1500


def test_npz_and_csv_round_trip(log, tmp_path):
    back = sh.load_log(log.save(tmp_path / "run.npz"))
    assert back.meta == log.meta
    for c in log.keys():
        np.testing.assert_array_equal(back[c], log[c])
    back = sh.load_log(log.save(tmp_path / "run.csv"))
    assert back.meta["seed"] == 2 and list(back.keys()) == list(log.keys())
    for c in log.keys():
        np.testing.assert_allclose(np.asarray(back[c], float), np.asarray(log[c], float), rtol=1e-8, atol=1e-12)
    assert back["pitch.counts"].dtype.kind == "i" and back["tick"].dtype == bool
    assert (tmp_path / "run.npz").stat().st_size < (tmp_path / "run.csv").stat().st_size


def test_log_format_doc_lists_every_signal():
    doc = (ROOT / "docs" / "log-format.md").read_text()
    for s in SIGNALS:
        assert f"`{s}`" in doc, s
