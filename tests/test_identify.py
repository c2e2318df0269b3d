"""Identification (codegen.identify, tvcfdi identify) on simulated logs with
known true parameters (tvcfdi.identification.experiments's truth mappings).

Tolerances: the current-loop check runs on the bench with the rotor held
(presliding 10 um: Remark 7's "without load" case, where Eq. 2 is the true
loop's class up to the sense filter); "true" is the output-error projection
of the linearised bench loop onto Eq. 2 (current_loop_truth). The test's
demand is a multi-level random sequence up to 0.8 A (2-8 ms holds, 12 s):
noise-free every estimate within 0.5 %, noisy within 5 %. A two-level
+-0.3 A demand settles on the same two ADC codes every time and their
rounding biased K_i by -0.84 % (test_binary_demand_quantisation_bias).
"""

import numpy as np
import pytest

from tvcfdi.main import main
from codegen.config import load_config
from codegen.identify import estimators as idf
from sim_harness.sim.config import load_config as sim_config
from tvcfdi.identification import experiments as ident

HELD = {"axes.pitch.bench.friction_presliding_rad": 1e-5}


@pytest.fixture(scope="module")
def truth():
    return ident.current_loop_truth(sim_config(None, HELD))


@pytest.mark.parametrize("noise,tol", [(False, {"L_m": 0.005, "R_m": 0.005, "K_i": 0.005}),
                                       (True, {"L_m": 0.05, "R_m": 0.05, "K_i": 0.05})])
def test_current_loop_estimates(truth, noise, tol):
    log = ident.simulate_experiment("current_loop", noise=noise, overrides=HELD)
    r = idf.identify_current_loop(log)
    for n, t in tol.items():
        assert abs(r.estimates[n].value / truth[n] - 1) < t, (n, r.estimates[n], truth[n])
        assert 0 < r.estimates[n].std < 0.2 * r.estimates[n].value
    assert r.estimates["K_p"].fixed and "scaling" in r.estimates["K_p"].note
    assert abs(r.nuisance["i_meas_1 offset"].value - 0.02) < 0.002   # the bench's sensor bias
    assert r.nrmse["i_meas_1"] < (0.02 if not noise else 0.15)


def test_current_loop_excludes_slides():
    """Seed 0's operator pushes break the friction away during the noisy test:
    those rows (encoder moving by 2 counts or more) are left out of the cost."""
    r = idf.identify_current_loop(ident.simulate_experiment("current_loop", noise=True, overrides=HELD))
    assert any("slid (encoder)" in f and "excluded" in f for f in r.identifiability)
    quiet = idf.identify_current_loop(ident.simulate_experiment("current_loop", noise=False, overrides=HELD))
    assert not any("slid" in f for f in quiet.identifiability)


def test_binary_demand_quantisation_bias():
    """The former recipe (+-0.3 A two-level, 3 s): noise-free K_i is biased by
    the 12-bit ADC (it settles on two codes); with a 20-bit ADC it is not."""
    kw = dict(duration_s=3.0, amplitude_a=0.3, hold_ms=4, levels="binary")
    tr = ident.current_loop_truth(sim_config(None, HELD), profile=ident.current_loop_profile(**kw))
    err = {}
    for bits in (12, 20):
        log = ident.simulate_experiment("current_loop", noise=False, overrides={**HELD, "sensors.current.adc_bits": bits}, **kw)
        err[bits] = idf.identify_current_loop(log).estimates["K_i"].value / tr["K_i"] - 1
    assert abs(err[12]) > 0.005 and abs(err[20]) < 0.001, err


def test_current_loop_uncertainty_grows_with_noise(truth):
    quiet = idf.identify_current_loop(ident.simulate_experiment("current_loop", noise=False, overrides=HELD))
    noisy = idf.identify_current_loop(ident.simulate_experiment("current_loop", noise=True, overrides=HELD))
    for n in ("L_m", "R_m", "K_i"):
        assert noisy.estimates[n].rel_std > 3 * quiet.estimates[n].rel_std


def _log_dict(log):
    return {c: np.asarray(log[c]) for c in log.columns}


@pytest.fixture(scope="module")
def cl_log():
    """1 s of the current-loop test, rotor blocked as the recipe says (free,
    the default bench's rotor slides at 0.8 A and the estimator refuses a
    1 s log that is mostly sliding: test_current_loop_refuses_a_sliding_log)."""
    return ident.simulate_experiment("current_loop", noise=True, duration_s=1.0, overrides=HELD)


def test_current_loop_refuses_a_sliding_log():
    with pytest.raises(idf.IdentificationError, match="slides during most of the current-loop test"):
        idf.identify_current_loop(ident.simulate_experiment("current_loop", noise=True, duration_s=1.0))


def test_bad_logs_say_what_is_missing(cl_log):
    d = _log_dict(cl_log)
    missing = {k: v for k, v in d.items() if k != "pitch.i_meas_1_raw"}
    with pytest.raises(idf.IdentificationError, match="missing column 'pitch.i_meas_1_raw'"):
        idf.identify_current_loop(missing)
    nan = dict(d)
    nan["pitch.i_meas_1_raw"] = d["pitch.i_meas_1_raw"].copy()
    nan["pitch.i_meas_1_raw"][123] = np.nan
    with pytest.raises(idf.IdentificationError, match="non-finite value.*row 123"):
        idf.identify_current_loop(nan)
    short = {k: v[:50] for k, v in d.items()}
    with pytest.raises(idf.IdentificationError, match="too short"):
        idf.identify_current_loop(short)
    flat = dict(d)
    flat["pitch.i_cmd"] = np.zeros_like(d["pitch.i_cmd"])
    with pytest.raises(idf.IdentificationError, match="no excitation"):
        idf.identify_current_loop(flat)
    big = dict(d)
    big["pitch.i_cmd"] = 5 * d["pitch.i_cmd"]
    with pytest.raises(idf.IdentificationError, match="breakaway"):
        idf.identify_current_loop(big)
    mech_missing = {k: v for k, v in d.items() if k != "pitch.beta"}
    with pytest.raises(idf.IdentificationError, match="missing column 'pitch.beta'"):
        idf.identify_mechanical(mech_missing)


def test_cli_writes_a_configuration_and_report(tmp_path, cl_log):
    logp = tmp_path / "cl.npz"
    cl_log.save(logp)
    out = tmp_path / "params.toml"
    assert main(["identify", str(logp), "--out", str(out)]) == 0
    new, old = load_config(out), load_config()
    assert set(new.raw) == set(old.raw)
    for key in old.raw:
        if key != "axes":
            assert new.raw[key] == old.raw[key]
    assert new.raw["axes"]["yaw"] == old.raw["axes"]["yaw"]
    assert new.raw["axes"]["pitch"]["bench"] == old.raw["axes"]["pitch"]["bench"]
    text = out.read_text()
    assert "identified from cl.npz (current_loop test), 1-sigma" in text
    assert new.axes["pitch"]["K_p"] == old.axes["pitch"]["K_p"]
    assert new.axes["pitch"]["L_m"] != old.axes["pitch"]["L_m"]
    rep = tmp_path / "params_report.md"
    assert "NRMSE" in rep.read_text() and (tmp_path / "params_report_figures" / "cl_current_loop.png").stat().st_size > 1000


def test_cli_bad_log_exits_nonzero(tmp_path, cl_log, capsys):
    d = _log_dict(cl_log)
    del d["pitch.i_meas_1_raw"]
    from sim_harness.sim.log import SimLog

    p = tmp_path / "bad.npz"
    SimLog(d, dict(cl_log.meta)).save(p)
    assert main(["identify", str(p), "--out", str(tmp_path / "x.toml")]) == 2
    assert "missing column 'pitch.i_meas_1_raw'" in capsys.readouterr().err
    assert not (tmp_path / "x.toml").exists()


def test_regenerated_coefficients_equal_resynthesis(tmp_path, cl_log):
    """Part 4, Python side: the closed-form coefficients of the default bank
    evaluated at the identified parameters equal a synthesis from scratch on
    the written parameter file."""
    from codegen.apps.fly_safe import fly_safe_banks

    logp = tmp_path / "cl.npz"
    cl_log.save(logp)
    out = tmp_path / "params.toml"
    assert main(["identify", str(logp), "--out", str(out), "--no-report"]) == 0
    new = load_config(out)
    old_bank = fly_safe_banks(load_config(), axes=["pitch"])["pitch"]["power_stage"]
    new_bank = fly_safe_banks(new, axes=["pitch"])["pitch"]["power_stage"]
    for fo, fn in zip(old_bank, new_bank):
        no, do = fo.numeric(new.axes["pitch"])
        nn, dn = fn.numeric()
        scale_o, scale_n = do[0], dn[0]
        np.testing.assert_allclose(do / scale_o, dn / scale_n, rtol=1e-12)
        for a, b in zip(no, nn):
            np.testing.assert_allclose(a / scale_o, b / scale_n, rtol=1e-12, atol=1e-12)


# --- mechanical test: nozzle side, theta as input ------------------------------------

#: what the mechanical test (48 s) identifies and the tolerance asserted
#: (relative). b_e = J_e a1 - L_a^2 d_s cancels ~80 % of J_e a1, so it
#: carries ~5x a1's error: the 48 s record (not the former 8 s) is what
#: brings it inside 0.5 % / 5 %.
MECH_TOL = {False: dict(a0=0.005, a1=0.005, c0=0.005, c1=0.005, k_s=0.005, d_s=0.005, L_g=0.005, b_e=0.005,
                        k_pot=0.01, tau_imu=0.02, D_imu=0.02),
            True: dict(a0=0.05, a1=0.05, c0=0.05, c1=0.05, k_s=0.05, d_s=0.05, L_g=0.05, b_e=0.05,
                       k_pot=0.02, tau_imu=0.1, D_imu=0.1)}


def mechanical_errors(r, truth=None, nozzle=None):
    """Relative errors of every identified quantity against the truth mapping."""
    truth = truth or ident.mechanical_truth()
    nozzle = nozzle or ident.nozzle_truth()
    err = {n: e.value / nozzle[n] - 1 for n, e in r.extra["combinations"].items()}
    err.update({n: r.estimates[n].value / truth[n] - 1 for n in ("k_s", "d_s", "L_g", "b_e")})
    err.update({n: r.nuisance[n].value / nozzle[n] - 1 for n in ("k_pot", "tau_imu", "D_imu")})
    return err


@pytest.fixture(scope="module")
def mech_known():
    t = ident.mechanical_truth()
    return {k: t[k] for k in ("k_e", "L_a", "J_e")}


@pytest.mark.parametrize("noise", [False, True])
def test_mechanical_identifiable_quantities(noise, mech_known):
    r = idf.identify_mechanical(ident.simulate_experiment("mechanical", noise=noise), known=mech_known)
    err = mechanical_errors(r)
    for n, tol in MECH_TOL[noise].items():
        assert abs(err[n]) < tol, (n, err[n], tol)
    # the cancellation stays visible: b_e is the worst-determined estimate,
    # but its predicted 2-sigma is inside the bench target on 48 s
    assert r.estimates["b_e"].rel_std > 3 * max(r.estimates[n].rel_std for n in ("k_s", "L_g"))
    assert 2 * r.estimates["b_e"].rel_std < 0.05
    assert not any("NOT identifiable" in f for f in r.identifiability)
    assert r.nrmse["y_a"] < (0.03 if not noise else 0.05)


def test_mechanical_reports_known_and_unidentified(mech_known):
    prior = load_config().axes["pitch"]
    r = idf.identify_mechanical(ident.simulate_experiment("mechanical", noise=False, duration_s=3.0), known=mech_known)
    for n in ("k_e", "L_a", "J_e"):
        assert r.estimates[n].fixed and r.estimates[n].value == mech_known[n]
    for n in idf.MOTOR_SIDE:
        assert r.estimates[n].fixed and r.estimates[n].value == prior[n]
        assert "not identified" in r.estimates[n].note
    assert any("not identified" in f and "eta" in f for f in r.identifiability)
    assert set(r.nrmse) == {"y_a", "beta"}


def test_short_mechanical_log_says_b_e_is_not_identifiable(mech_known):
    """On a short log the identifiability check says quantitatively that b_e
    misses the target (predicted 2-sigma vs target, cancellation factor,
    record needed) and the parameter file says so next to the value."""
    from codegen.identify.report import identified_table

    r = idf.identify_mechanical(ident.simulate_experiment("mechanical", noise=False, duration_s=3.0), known=mech_known,
                                target_rel=0.005)
    f = [x for x in r.identifiability if x.startswith("b_e: NOT identifiable")]
    assert f and "cancellation factor 5." in f[0] and "2-sigma" in f[0] and "s of record" in f[0], f
    assert "NOT identifiable" in r.estimates["b_e"].note and "NOT" not in r.estimates["k_s"].note
    line = next(x for x in identified_table("pitch", ident.truth_values(), [r]).splitlines()
                if x.startswith("b_e ="))
    assert "NOT identifiable to the target from this experiment" in line


def test_mechanical_combinations_invert(mech_known):
    t = ident.mechanical_truth()
    back = idf.physical_from_combinations(idf.nozzle_combinations(t), mech_known)
    for n, v in back.items():
        assert v == pytest.approx(t[n], rel=1e-12)


def test_mechanical_refuses_a_large_swing(mech_known):
    log = ident.simulate_experiment("mechanical", noise=False, duration_s=3.0, amplitude_a=4.0, f0_hz=1.0, f1_hz=1.5, rise=0.0)
    with pytest.raises(idf.IdentificationError, match="linearisation"):
        idf.identify_mechanical(log, known=mech_known)


# --- fault-free residual RMS, identified vs true parameters --------------------------

def _identify_to(tmp_path, noise, J_e):
    cl = ident.simulate_experiment("current_loop", noise=noise)
    me = ident.simulate_experiment("mechanical", noise=noise)
    cl.save(tmp_path / "cl.npz")
    me.save(tmp_path / "me.npz")
    out = tmp_path / "params.toml"
    assert main(["identify", str(tmp_path / "cl.npz"), str(tmp_path / "me.npz"), "--out", str(out),
                 "--no-report", "--fix", f"J_e={J_e!r}"]) == 0
    truth = ident.write_truth_config(tmp_path / "truth.toml", ident.truth_values())
    return out, truth


def test_residual_rms_identified_vs_true(tmp_path):
    """Short experiments (10 s each); the full ones are in the benchmark and
    test_residual_rms_full_experiments_and_firmware."""
    from sim_harness.sim.simulator import simulate

    out, truth = _identify_to(tmp_path, True, ident.mechanical_truth()["J_e"])
    logs = {e: simulate(experiment=e, duration=10.0, seed=1) for e in ("step", "sine", "mission")}
    a, b = ident.residual_rms(out, logs), ident.residual_rms(truth, logs)
    for e in logs:
        for r in a[e]:
            assert a[e][r] <= 1.2 * b[e][r], (e, r, a[e][r] / b[e][r])
