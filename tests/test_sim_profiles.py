"""Reference profiles of the three experiments and user CSV profiles."""

import numpy as np
import pytest

import sim_harness as sh
from sim_harness.sim.profiles import EXPERIMENTS


def test_steps_increase_in_amplitude():
    p = sh.make_profile("step", amplitudes_deg=(1, 2, 4), hold_s=0.5, rest_s=0.2)
    levels = np.degrees(p.values["pitch"])
    peaks = [levels[(p.time >= a) & (p.time < a + 2.0)].max() for a in (0.2, 2.2, 4.2)]
    assert peaks == pytest.approx([1, 2, 4])
    assert levels.min() == pytest.approx(-4)
    assert np.all(p.values["yaw"] == 0)
    assert len(np.unique(np.round(levels, 9))) == 7


def test_sine_sweep_reaches_1p5_hz_within_the_rate_limit():
    p = sh.make_profile("sine", Ts=1e-3)
    b = p.values["pitch"]
    zc = p.time[1:][np.diff(np.signbit(b)) != 0]
    f_inst = 0.5 / np.diff(zc)
    assert f_inst[-5:].mean() == pytest.approx(1.5, rel=0.05)
    assert f_inst[0] < 0.35 and np.all(np.diff(f_inst) > -0.05)   # a sweep upwards
    rate = np.degrees(np.abs(np.diff(b))) / 1e-3
    assert rate.max() <= 15.0 * 1.05
    assert np.degrees(np.abs(b)).max() == pytest.approx(5.0, rel=0.02)


def test_mission_phases():
    p = sh.make_profile("mission")
    t, b = p.time, np.degrees(np.abs(p.values["pitch"]))
    assert t[-1] == pytest.approx(200.0, abs=1e-2)
    boost, landing = b[(t > 105) & (t < 125)], b[t > 165]
    calm = b[((t > 40) & (t < 95)) | ((t > 135) & (t < 158))]
    assert boost.min() > 4.0 and landing.max() > 4.0
    assert calm.max() < 0.5 * min(boost.max(), landing.max())
    assert np.degrees(np.abs(np.diff(p.values["pitch"]))).max() / 1e-3 <= 15.0 + 1e-9
    assert b.max() <= 9.0


def test_both_axes_and_defaults():
    p = sh.make_profile("sine", duration=5.0, axes=("pitch", "yaw"))
    np.testing.assert_array_equal(p.values["pitch"], p.values["yaw"])
    m = sh.make_profile("mission", duration=50.0, axes=("pitch", "yaw"))
    assert not np.allclose(m.values["pitch"], m.values["yaw"])   # each axis its own flight
    np.testing.assert_array_equal(m.values["pitch"], sh.make_profile("mission", duration=50.0).values["pitch"])
    assert set(EXPERIMENTS) >= {"step", "sine", "mission", "current_step", "current_ramp"}
    assert sh.make_profile("current_step").kind == "current"


def test_csv_profile_round_trip(tmp_path):
    f = tmp_path / "prof.csv"
    f.write_text("# my profile\ntime_s,pitch_deg,yaw_rad\n0,0,0\n1,2,0.01\n2,2,0.02\n")
    p = sh.make_profile(str(f), Ts=1e-3)
    assert p.kind == "position" and p.time.size == 2000
    assert np.degrees(p.values["pitch"][500]) == pytest.approx(1.0)
    assert p.values["yaw"][1500] == pytest.approx(0.015)
    log = sh.simulate(experiment=str(f), duration=0.3, progress=False)
    assert log.meta["experiment"] == "prof.csv"


@pytest.mark.parametrize("text, field", [
    ("t,pitch_deg\n0,1\n1,2\n", "time_s"),
    ("time_s,roll_deg\n0,1\n1,2\n", "roll_deg"),
    ("time_s,pitch_deg\n0,1\n1,abc\n", "line 3, column pitch_deg"),
    ("time_s,pitch_deg\n0,1\n0,2\n", "line 3, column time_s"),
    ("time_s,pitch_deg\n0,1\n1\n", "line 3"),
    ("time_s,pitch_deg,yaw_a\n0,1,1\n1,2,2\n", "yaw_a"),
    ("time_s,pitch_deg\n0,1\n", "<data>"),
    ("", "<header>"),
])
def test_bad_csv_profile_names_file_and_field(tmp_path, text, field):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(sh.ProfileError) as err:
        sh.make_profile(str(f))
    assert err.value.field == field
    assert str(f) in str(err.value)


def test_unknown_experiment_and_bad_parameters():
    with pytest.raises(sh.ProfileError, match="unknown experiment"):
        sh.make_profile("zigzag")
    with pytest.raises(sh.ProfileError, match="bad parameters"):
        sh.make_profile("sine", frequency_hz=3)
