"""Fault injection: scheduled samples, both modes, every type, bad files."""
import math
from pathlib import Path

import numpy as np
import pytest

import sim_harness as sh

ROOT = Path(__file__).resolve().parent.parent
RAW = {"i_ref": "i_ref_raw", "i_meas_1": "i_meas_1_raw", "i_meas_2": "i_meas_2_raw", "beta": "beta_raw",
       "y_a": "y_a_raw", "theta": "theta", "theta_dot_f": "theta_dot_f"}
PLANT = ("theta_true", "beta_true", "i_true", "i_cmd", "force", "theta_dot_true")
START, STOP, DUR = 0.30025, 0.6, 0.8      # start between log rows on purpose
KW = dict(experiment="sine", duration=DUR, seed=3, progress=False)


def scenario(mode, *faults):
    return {"scenario": {"mode": mode}, "fault": list(faults)}


def bias(signal, magnitude, **kw):
    return {"axis": "pitch", "signal": signal, "type": "bias", "magnitude": magnitude,
            "start_s": START, "stop_s": STOP, **kw}


def expected_rows(t, dt):
    k = np.rint(t / dt)
    return (k >= math.ceil(START / dt)) & (k < math.ceil(STOP / dt))


@pytest.fixture(scope="module")
def clean():
    return sh.simulate(**KW)


@pytest.mark.parametrize("signal, magnitude", [
    ("i_ref", 3.0), ("i_meas_1", 3.0), ("i_meas_2", -3.0), ("beta", math.radians(2)), ("y_a", 0.015),
    ("theta", 4 * 2 * math.pi), ("theta_dot_f", 5.0)])
def test_virtual_fault_lands_exactly_and_nothing_reacts(clean, signal, magnitude):
    log = sh.simulate(scenario=scenario("virtual", bias(signal, magnitude)), **KW)
    on = expected_rows(log.time, log.meta["log_period_s"])
    truth = log[f"pitch.fault.{signal}"]
    np.testing.assert_allclose(truth[on], magnitude, rtol=1e-12, atol=1e-12)
    assert np.all(truth[~on] == 0)
    delta = log[f"pitch.{RAW[signal]}"] - clean[f"pitch.{RAW[signal]}"]
    np.testing.assert_allclose(delta[on], magnitude, rtol=1e-9, atol=1e-12)
    assert np.all(delta[~on] == 0)
    for name in PLANT:   # Remark 8: the loops never see a virtual fault
        np.testing.assert_array_equal(log[f"pitch.{name}"], clean[f"pitch.{name}"])


def test_virtual_power_unit_fault_alters_the_demand_reading(clean):
    log = sh.simulate(scenario=scenario("virtual", bias("power_unit", 3.0)), **KW)
    on = expected_rows(log.time, log.meta["log_period_s"])
    delta = log["pitch.i_ref_raw"] - clean["pitch.i_ref_raw"]
    np.testing.assert_allclose(delta[on], 3.0, atol=1e-12)
    assert np.all(delta[~on] == 0)
    np.testing.assert_array_equal(log["pitch.i_true"], clean["pitch.i_true"])


def first_difference(a, b):
    d = np.nonzero(a != b)[0]
    return d[0] if d.size else None


@pytest.mark.parametrize("signal, magnitude", [("i_meas_1", 3.0), ("power_unit", 3.0), ("theta", -0.05)])
def test_physical_fault_enters_the_loops_on_schedule(clean, signal, magnitude):
    log = sh.simulate(scenario=scenario("physical", bias(signal, magnitude)), **KW)
    dt = log.meta["log_period_s"]
    on = expected_rows(log.time, dt)
    k0 = int(np.argmax(on))
    truth = log[f"pitch.fault.{signal}"]
    if signal == "theta":  # applied in whole counts
        cpr = 2000 / (2 * math.pi)
        np.testing.assert_allclose(truth[on], round(magnitude * cpr) / cpr, atol=1e-12)
    else:
        np.testing.assert_allclose(truth[on], magnitude, atol=1e-12)
    assert np.all(truth[~on] == 0)
    # the plant is untouched before the onset row, then reacts
    first = first_difference(log["pitch.i_true"], clean["pitch.i_true"])
    assert first is not None
    if signal == "theta":  # the position loop reads the encoder on ticks only
        assert k0 <= first <= k0 + 2 * round(1e-3 / dt)
    else:
        assert first == k0 + 1
    if signal == "i_meas_1":
        # the drive regulates the faulty reading: the true current dips at once,
        # then the speed loop restores it while the reading stays 3 A off
        early = (log.time > START) & (log.time < START + 0.015)
        assert (log["pitch.i_true"] - clean["pitch.i_true"])[early].min() < -1.0
        late = (log.time > START + 0.15) & (log.time < STOP)
        assert np.abs((log["pitch.i_true"] - clean["pitch.i_true"])[late]).mean() < 0.1
        assert (log["pitch.i_meas_1"] - clean["pitch.i_meas_1"])[late].mean() == pytest.approx(3.0, abs=0.1)
    if signal == "power_unit":
        np.testing.assert_allclose((log["pitch.i_target"] - log["pitch.i_cmd"])[on & (np.abs(log["pitch.i_cmd"]) < 20)], 3.0, atol=1e-9)
        # in physical mode the demand reading is not altered directly: the loop moves it
        assert np.abs(log["pitch.i_ref_raw"][~on & (log.time < START)] - clean["pitch.i_ref_raw"][~on & (log.time < START)]).max() == 0


@pytest.mark.parametrize("mode", ["virtual", "physical"])
def test_encoder_fault_reaches_the_position_loop_only_when_physical(mode):
    log = sh.simulate(scenario=scenario(mode, bias("theta", 0.2)), **KW)
    ticks = log["tick"]
    on = expected_rows(log.time, log.meta["log_period_s"]) & ticks
    counts, loop = log["pitch.counts"][ticks], log["pitch.counts_loop"][ticks]
    phase = sh.load_config().get("sensors.encoder.phase_counts")
    healthy = np.floor(log["pitch.theta_true"][ticks] * 2000 / (2 * math.pi) + phase).astype(np.int64)
    if mode == "physical":
        np.testing.assert_array_equal(counts, loop)
    else:
        np.testing.assert_array_equal(loop, healthy)
        assert np.all(counts[on[ticks]] - loop[on[ticks]] == round(0.2 * 2000 / (2 * math.pi)))


def test_fault_types_shapes():
    t0, t1 = 0.2, 0.7
    faults = [
        {"axis": "pitch", "signal": "y_a", "type": "drift", "rate": 2.0, "unit": "mm", "start_s": t0, "stop_s": t1},
        {"axis": "pitch", "signal": "beta", "type": "stuck", "start_s": t0, "stop_s": t1},
        {"axis": "pitch", "signal": "i_meas_2", "type": "noise", "sigma": 0.5, "start_s": t0, "stop_s": t1},
        {"axis": "pitch", "signal": "i_meas_1", "type": "intermittent", "magnitude": 2.0, "period_s": 0.1,
         "duty": 0.25, "start_s": t0, "stop_s": t1},
        {"axis": "pitch", "signal": "i_ref", "type": "scale", "factor": 1.5, "start_s": t0, "stop_s": t1},
        {"axis": "yaw", "signal": "i_ref", "type": "stuck", "value": 7.0, "start_s": t0, "stop_s": t1},
    ]
    kw = dict(experiment="sine", duration=0.9, seed=8, progress=False)
    log = sh.simulate(scenario=scenario("virtual", *faults), **kw)
    clean = sh.simulate(**kw)
    t = log.time
    on = (t >= t0 - 1e-12) & (t < t1 - 1e-12)
    np.testing.assert_allclose(log["pitch.fault.y_a"][on], 2e-3 * (t[on] - t0), atol=1e-15)
    held = log["pitch.beta_raw"][on]
    assert np.all(held == held[0]) and held[0] == clean["pitch.beta_raw"][np.argmax(on)]
    np.testing.assert_array_equal(log["pitch.beta_raw"][~on], clean["pitch.beta_raw"][~on])
    noise = log["pitch.fault.i_meas_2"][on]
    assert 0.4 < noise.std() < 0.6 and abs(noise.mean()) < 0.1
    inter = log["pitch.fault.i_meas_1"][on]
    assert set(np.unique(inter)) == {0.0, 2.0}
    assert (inter > 0).mean() == pytest.approx(0.25, abs=0.02)
    np.testing.assert_allclose(log["pitch.i_ref_raw"][on], 1.5 * clean["pitch.i_ref_raw"][on], atol=1e-12)
    np.testing.assert_allclose(log["yaw.i_ref_raw"][on], 7.0, atol=1e-12)


def test_shipped_scenarios_are_the_papers():
    paths = sorted((ROOT / "scenarios").glob("*.toml"))
    assert len(paths) >= 5
    scen = {p.stem: sh.load_scenario(p) for p in paths}
    ps = scen["ps_unit_then_sensor1"].faults
    assert [(f.signal, f.magnitude, f.start_s) for f in ps] == [("power_unit", 3.0, 10.0), ("i_meas_1", 3.0, 20.0)]
    assert [(f.signal, f.magnitude) for f in scen["ps_second_sensor"].faults] == [("i_meas_2", 3.0)]
    ma = scen["ma_beta_then_ya"].faults
    assert ma[0].signal == "beta" and ma[0].magnitude == pytest.approx(math.radians(2)) and ma[0].start_s == 10
    assert ma[1].signal == "y_a" and ma[1].magnitude == pytest.approx(0.015) and ma[1].start_s == 20
    assert scen["ma_theta_4rev"].faults[0].magnitude == pytest.approx(8 * math.pi)
    assert all(s.mode == "virtual" for n, s in scen.items() if n.startswith(("ps_", "ma_")))
    for s in scen.values():  # every shipped file runs
        log = sh.simulate(scenario=s, duration=0.2, progress=False)
        assert len(log) == 400


BAD = [
    ('[scenario]\nmode = "sideways"\n', "scenario.mode"),
    ('[[fault]]\naxis = "pitch"\nsignal = "beta"\ntype = "bias"\nstart_s = 1\n', "fault[0].magnitude"),
    ('[[fault]]\naxis = "pitch"\nsignal = "bogus"\ntype = "bias"\nmagnitude = 1\nstart_s = 1\n', "fault[0].signal"),
    ('[[fault]]\naxis = "roll"\nsignal = "beta"\ntype = "bias"\nmagnitude = 1\nstart_s = 1\n', "fault[0].axis"),
    ('[[fault]]\naxis = "pitch"\nsignal = "beta"\ntype = "bias"\nmagnitude = 1\nunit = "A"\nstart_s = 1\n', "fault[0].unit"),
    ('[[fault]]\naxis = "pitch"\nsignal = "beta"\ntype = "bias"\nmagnitude = 1\nstart_s = 2\nstop_s = 1\n', "fault[0].stop_s"),
    ('[[fault]]\naxis = "pitch"\nsignal = "beta"\ntype = "wobble"\nstart_s = 1\n', "fault[0].type"),
    ('[[fault]]\naxis = "pitch"\nsignal = "beta"\ntype = "bias"\nmagnitude = "big"\nstart_s = 1\n', "fault[0].magnitude"),
    ('[[fault]]\naxis = "pitch"\nsignal = "beta"\ntype = "bias"\nmagnitude = 1\nstart_s = 1\nsigma = 2\n', "fault[0].sigma"),
    ('[[fault]]\naxis = "pitch"\nsignal = "beta"\ntype = "bias"\nmagnitude = 1\n', "fault[0].start_s"),
    ('[scenario\n', "<syntax>"),
    ('[extra]\n', "extra"),
    ('[disturbances]\npulse_rate = 2\n', "disturbances.pulse_rate"),
    ('[disturbances]\nenabled = "no"\n', "disturbances.enabled"),
]


@pytest.mark.parametrize("text, field", BAD)
def test_bad_scenario_names_file_and_field(tmp_path, text, field):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(sh.ScenarioError) as err:
        sh.load_scenario(path)
    assert err.value.field == field
    assert str(path) in str(err.value) and field in str(err.value)
