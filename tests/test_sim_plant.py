"""Physics checks of the simulated bench (sim_harness), against references
written here from first principles, not taken from the simulator's code."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import sim_harness as sh
from sim_harness.sim.plant import build_plant

QUIET = {"simulator.disturbances.enabled": False}
IDEAL = {  # no friction, ideal screw: every watt is accounted for exactly
    "axes.pitch.bench.friction_static_a": 0.0, "axes.pitch.bench.friction_coulomb_a": 0.0,
    "axes.yaw.bench.friction_static_a": 0.0, "axes.yaw.bench.friction_coulomb_a": 0.0,
    "axes.pitch.bench.eta": 1.0, "axes.yaw.bench.eta": 1.0,
}


def reference_strokes(cfg, beta):
    """Actuator strokes (m) from the gimbal drawing: nozzle R = Ry(bp) Rx(by)
    (intrinsic Y then X), rod ends at h below the gimbal, at +x (pitch) and
    -y (yaw), anchors l0 straight above."""
    h = cfg.get("simulator.gimbal.attach_below_gimbal_m")
    l0 = cfg.get("simulator.gimbal.actuator_length_m")
    beta = np.atleast_2d(beta)
    R = Rotation.from_euler("YX", beta).as_matrix()
    out = []
    for axis, p in (("pitch", np.array([cfg.bench("pitch", "L_a"), 0, -h])),
                    ("yaw", np.array([0, -cfg.bench("yaw", "L_a"), -h]))):
        anchor = p + np.array([0, 0, l0])
        out.append(np.linalg.norm(R @ p - anchor, axis=1) - l0)
    return np.stack(out, axis=1)


def reference_jacobian(cfg, beta, h=1e-7):
    J = np.zeros((2, 2))
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        J[:, j] = (reference_strokes(cfg, beta + e)[0] - reference_strokes(cfg, beta - e)[0]) / (2 * h)
    return J


def settle(log, name, t0):
    return log[name][log.time >= t0].mean()


def test_geometry_matches_drawing_and_is_asymmetric():
    cfg = sh.load_config()
    plant = build_plant(cfg)
    rng = np.random.default_rng(1)
    beta = rng.uniform(-0.17, 0.17, (200, 2))
    s, J = plant.strokes(beta)
    np.testing.assert_allclose(s, reference_strokes(cfg, beta), atol=1e-12)
    for b, Jb in zip(beta[:20], J[:20]):
        np.testing.assert_allclose(Jb, reference_jacobian(cfg, b), rtol=1e-6, atol=1e-9)
    # small deflections: stroke = L_a beta (Eq. 4's linear geometry)
    s0, J0 = plant.strokes(np.zeros((1, 2)))
    np.testing.assert_allclose(J0[0], np.diag([cfg.bench("pitch", "L_a"), cfg.bench("yaw", "L_a")]), rtol=1e-12)
    # the full-range geometry is not symmetric, and pitch moves the yaw actuator
    nine = math.radians(9)
    s_pm = plant.strokes(np.array([[nine, 0], [-nine, 0]]))[0]
    assert abs(s_pm[0, 0] + s_pm[1, 0]) > 1e-4
    assert abs(s_pm[0, 1]) > 1e-4


def test_power_balance_is_exact_without_friction():
    """d/dt (magnetic + kinetic + spring + gravity energy) = v i - losses + disturbance power."""
    cfg = sh.load_config(overrides=IDEAL)
    plant = build_plant(cfg)
    rng = np.random.default_rng(2)
    mgl = (cfg.get("simulator.gimbal.engine_mass_kg") * cfg.get("simulator.gimbal.gravity_m_s2")
           * cfg.get("simulator.gimbal.cog_distance_m"))
    n = plant.n_states
    for _ in range(25):
        x = np.zeros(2 * n)
        for k, axis in enumerate(cfg.axes):
            x[plant.state_index(axis, "beta")] = rng.uniform(-0.15, 0.15)
            x[plant.state_index(axis, "theta_dot")] = rng.uniform(-40, 40)
            x[plant.state_index(axis, "beta_dot")] = rng.uniform(-0.3, 0.3)
            x[plant.state_index(axis, "i")] = rng.uniform(-20, 20)
            x[plant.state_index(axis, "i_f")] = rng.uniform(-20, 20)
            x[plant.state_index(axis, "x_ci")] = rng.uniform(-5, 5)
            x[plant.state_index(axis, "x_vi")] = rng.uniform(-5, 5)
        beta0 = np.array([x[plant.state_index(a, "beta")] for a in cfg.axes])
        for k, axis in enumerate(cfg.axes):  # link compressed by up to +-50 um
            x[plant.state_index(axis, "theta")] = ((reference_strokes(cfg, beta0)[0, k] + rng.uniform(-5e-5, 5e-5))
                                                   / cfg.bench(axis, "L_g"))
        d_m, d_n = rng.uniform(-0.01, 0.01, 2), rng.uniform(-3, 3, 2)
        u = plant.inputs(omega_cmd=rng.uniform(-30, 30, 2), d_motor=d_m, d_nozzle=d_n)
        dx, aux = plant.derivative(x, u)
        beta = np.array([x[plant.state_index(a, "beta")] for a in cfg.axes])
        beta_dot = np.array([x[plant.state_index(a, "beta_dot")] for a in cfg.axes])
        J = reference_jacobian(cfg, beta)
        s = reference_strokes(cfg, beta)[0]
        dE, p_in = 0.0, 0.0
        for k, axis in enumerate(cfg.axes):
            b = lambda nm: cfg.bench(axis, nm)
            g = lambda nm: x[plant.state_index(axis, nm)]
            dg = lambda nm: dx[plant.state_index(axis, nm)]
            delta = b("L_g") * g("theta") - s[k]
            delta_dot = b("L_g") * g("theta_dot") - J[k] @ beta_dot
            dE += (b("L") * g("i") * dg("i") + b("J_a") * g("theta_dot") * dg("theta_dot")
                   + b("J_e") * g("beta_dot") * dg("beta_dot") + b("k_s") * delta * delta_dot)
            v = aux[k, 2]
            p_in += (v * g("i") - b("R") * g("i") ** 2 - b("b_a") * g("theta_dot") ** 2
                     - b("b_e") * g("beta_dot") ** 2 - b("d_s") * delta_dot ** 2
                     + d_m[k] * g("theta_dot") + d_n[k] * g("beta_dot"))
            assert aux[k, 3] == pytest.approx(b("k_s") * delta + b("d_s") * delta_dot, rel=1e-6, abs=1e-6)
        bp, by = beta
        dE += mgl * (math.sin(bp) * math.cos(by) * beta_dot[0] + math.cos(bp) * math.sin(by) * beta_dot[1])
        assert dE == pytest.approx(p_in, rel=1e-6, abs=1e-6)


def test_friction_and_screw_efficiency_only_dissipate():
    cfg = sh.load_config()
    plant = build_plant(cfg)
    rng = np.random.default_rng(3)
    for _ in range(300):
        x = np.zeros(2 * plant.n_states)
        for axis in cfg.axes:
            zmax = cfg.bench(axis, "friction_presliding_rad")
            x[plant.state_index(axis, "theta_dot")] = rng.choice([rng.uniform(-1, 1), rng.uniform(-40, 40)])
            x[plant.state_index(axis, "theta")] = rng.uniform(-50, 50)
            x[plant.state_index(axis, "beta")] = rng.uniform(-0.15, 0.15)
            x[plant.state_index(axis, "i")] = rng.uniform(-10, 10)
            x[plant.state_index(axis, "z")] = rng.uniform(-1, 1) * zmax * cfg.bench(axis, "friction_coulomb_a") / cfg.bench(axis, "friction_static_a")
        dx, aux = plant.derivative(x, plant.inputs())
        for k, axis in enumerate(cfg.axes):
            b = lambda nm: cfg.bench(axis, nm)
            w = x[plant.state_index(axis, "theta_dot")]
            z, zdot = x[plant.state_index(axis, "z")], dx[plant.state_index(axis, "z")]
            sigma0 = b("friction_static_a") * b("k_t") / b("friction_presliding_rad")
            T_f = aux[k, 5]
            assert T_f * w - sigma0 * z * zdot >= -1e-12          # friction never creates energy
            T_load = b("k_t") * x[plant.state_index(axis, "i")] - T_f - b("J_a") * dx[plant.state_index(axis, "theta_dot")]
            assert (T_load - b("L_g") * aux[k, 3]) * w >= -1e-9   # nor does the screw


def _hold_at(beta_deg, overrides, duration=3.0):
    prof = sh.make_profile("step", duration=duration, amplitudes_deg=(beta_deg,), hold_s=10.0, rest_s=0.2)
    return sh.simulate(experiment=prof, overrides={**QUIET, **overrides}, progress=False)


def test_static_current_to_force_gain_and_stroke_geometry():
    """At rest against gravity: k_t i = L_g F (ideal screw), J(beta)^T F = m g l dV,
    and the compliant link closes the stroke: L_g theta - F/k_s = s(beta)."""
    cfg = sh.load_config(overrides=IDEAL)
    log = _hold_at(5.0, IDEAL)
    t0 = 2.5
    beta = np.array([settle(log, "pitch.beta_true", t0), settle(log, "yaw.beta_true", t0)])
    mgl = (cfg.get("simulator.gimbal.engine_mass_kg") * cfg.get("simulator.gimbal.gravity_m_s2")
           * cfg.get("simulator.gimbal.cog_distance_m"))
    tau_g = -mgl * np.array([math.sin(beta[0]) * math.cos(beta[1]), math.cos(beta[0]) * math.sin(beta[1])])
    F = np.linalg.solve(reference_jacobian(cfg, beta).T, -tau_g)
    i_expected = cfg.bench("pitch", "L_g") * F[0] / cfg.bench("pitch", "k_t")
    assert settle(log, "pitch.i_true", t0) == pytest.approx(i_expected, rel=0.01)
    assert settle(log, "pitch.force", t0) == pytest.approx(F[0], rel=0.01)
    stroke = reference_strokes(cfg, beta)[0]
    for k, axis in enumerate(cfg.axes):
        closed = (cfg.bench(axis, "L_g") * settle(log, f"{axis}.theta_true", t0)
                  - settle(log, f"{axis}.force", t0) / cfg.bench(axis, "k_s"))
        assert closed == pytest.approx(stroke[k], abs=2e-7)


def test_step_response_within_bench_accuracy():
    """Table 3: ~0.1 deg static and ~0.5 deg dynamic accuracy (friction on)."""
    cfg = sh.load_config()
    step = 3.0
    log = _hold_at(step, {}, duration=2.5)
    t, b = log.time, np.degrees(log["pitch.beta_true"])
    # the deflection the commanded ticks correspond to through the true geometry
    target_stroke = cfg.identified("pitch", "L_g") * log["pitch.theta_ref"][-1]
    grid = np.radians(np.linspace(0, 2 * step, 4001))
    target = np.degrees(np.interp(target_stroke, reference_strokes(cfg, np.c_[grid, 0 * grid])[:, 0], grid))
    final = b[t > 2.0].mean()
    assert abs(final - target) < 0.1
    assert b.max() - final < 0.5
    after = t - 0.2
    rise = after[np.argmax(b > 0.9 * final)] - after[np.argmax(b > 0.1 * final)]
    assert 0.02 < rise < 0.3
    assert np.all(np.abs(log["pitch.i_true"]) <= cfg.get("simulator.drive.current_limit_a") + 0.5)


def test_sine_tracking_within_dynamic_accuracy():
    log = sh.simulate(experiment="sine", duration=12.0, seed=4, progress=False)
    err = np.degrees(log["pitch.beta_true"] - log["pitch.beta_ref"])
    assert np.abs(err[log.time > 1.0]).max() < 0.5


def test_static_friction_breakaway_near_one_amp():
    """Current-mode ramp (loops open, as in the paper's identification): the
    EMA sticks below the ~1 A static threshold and breaks away at it."""
    cfg = sh.load_config()
    log = sh.simulate(experiment="current_ramp", duration=3.0, overrides=QUIET, progress=False,
                      profile_params={"rate_a_s": 0.5, "start_s": 0.1, "peak_a": 1.5})
    i, w = log["pitch.i_true"], log["pitch.theta_dot_true"]
    moving = np.abs(w) > 0.05
    i_break = i[np.argmax(moving)]
    assert moving.any()
    assert i_break == pytest.approx(cfg.bench("pitch", "friction_static_a"), rel=0.08)
    stuck = i < 0.9 * cfg.bench("pitch", "friction_static_a")
    assert np.ptp(log["pitch.counts"][stuck]) <= 2      # no more than presliding before breakaway
    assert np.ptp(log["pitch.counts"]) > 20             # and clearly sliding after it


def test_friction_hysteresis_between_coulomb_and_static_levels():
    """0.85 A lies between the Coulomb (0.75 A) and static (1 A) levels: from
    rest the EMA stays stuck; once broken loose by a 1.2 A kick it keeps sliding."""
    t = sh.make_profile("current_step", duration=1.5).time
    hold = np.where(t > 0.05, 0.85, 0.0)
    kick = np.interp(t, [0, 0.05, 0.3, 0.4, 1.5], [0, 0, 1.2, 0.85, 0.85])
    runs = {}
    for name, demand in (("hold", hold), ("kick", kick)):
        prof = sh.Profile(name, "current", t, {"pitch": demand, "yaw": 0 * t})
        runs[name] = sh.simulate(experiment=prof, overrides=QUIET, progress=False)
    assert np.ptp(runs["hold"]["pitch.counts"]) <= 2
    log = runs["kick"]
    after = log.time > 0.45
    assert np.ptp(log["pitch.counts"][after]) > 20
    assert np.abs(log["pitch.i_true"][after] - 0.85).max() < 0.1


@pytest.mark.parametrize("action", ["hold", "disable"])
def test_limit_switch_stops_a_runaway(action):
    """Physical-mode -4 rev encoder fault: the loop runs the nozzle out until the
    limit switch trips; in virtual mode (Remark 8) nothing reacts."""
    ov = {**QUIET, "simulator.limit_switches.action": action}
    cfg = sh.load_config(overrides=ov)
    scen = {"scenario": {"mode": "physical"},
            "fault": [{"axis": "pitch", "signal": "theta", "type": "bias", "magnitude": -4, "unit": "rev",
                       "start_s": 0.5}]}
    log = sh.simulate(experiment="sine", scenario=scen, duration=3.0, overrides=ov, progress=False,
                      profile_params={"amplitude_deg": 1.0})
    lim = cfg.get("simulator.limit_switches.angle_deg")
    beta = np.degrees(log["pitch.beta_true"])
    assert log["pitch.tripped"][-1]
    assert not log["pitch.tripped"][log.time < 0.5].any()
    # "hold" brakes actively; "disable" lets the engine coast on past the switch
    assert lim < beta.max() < lim + (1.0 if action == "hold" else 3.0)
    assert log["pitch.limit_pos"].any()
    after = log.time > log.time[np.argmax(log["pitch.tripped"])] + 0.5
    if action == "hold":   # speed set-point 0: the nozzle stays out near the switch
        assert beta[after].min() > lim - 1.0
    else:                  # drive off: no current, gravity pulls the engine back
        assert np.abs(log["pitch.i_cmd"][after]).max() == 0.0
        assert beta[-1] < beta.max() - 2.0
    scen["scenario"]["mode"] = "virtual"
    log_v = sh.simulate(experiment="sine", scenario=scen, duration=3.0, overrides=ov, progress=False,
                        profile_params={"amplitude_deg": 1.0})
    assert not log_v["pitch.tripped"].any()
    assert np.degrees(np.abs(log_v["pitch.beta_true"])).max() < 1.5


def test_limit_switch_cuts_an_open_loop_current_demand():
    log = sh.simulate(experiment="current_step", duration=1.5, overrides=QUIET, progress=False,
                      profile_params={"amplitude_a": 4.0})
    tripped = log["pitch.tripped"]
    assert tripped.any() and not tripped[0]
    k = np.argmax(tripped)
    assert np.all(log["pitch.i_cmd"][k + 1:] == 0.0) and log["pitch.i_cmd"][k - 2] == pytest.approx(4.0)
    assert np.degrees(log["pitch.beta_true"]).max() < 12.0


def test_integration_step_converged():
    """Halving the RK4 step: open loop (current mode, through stick and slip)
    and closed loop agree far below an encoder count and the bench accuracy."""
    t = sh.make_profile("current_step", duration=1.0).time
    prof = sh.Profile("sine_current", "current", t, {"pitch": 3 * np.sin(2 * np.pi * 2 * t),
                                                     "yaw": 2 * np.sin(2 * np.pi * 3 * t)})
    count = 2 * math.pi / 2000
    # closed loop: a count flip may change one PWM step, hence the looser current bound
    for kw, i_tol in ((dict(experiment=prof), 0.01), (dict(experiment="sine", duration=2.0, seed=5), 0.1)):
        a = sh.simulate(**kw, overrides=QUIET, progress=False)
        b = sh.simulate(**kw, overrides={**QUIET, "simulator.substeps_per_ms": 20}, progress=False)
        for axis in ("pitch", "yaw"):
            assert np.abs(a[f"{axis}.theta_true"] - b[f"{axis}.theta_true"]).max() < 0.3 * count
            assert np.abs(a[f"{axis}.i_true"] - b[f"{axis}.i_true"]).max() < i_tol
            assert np.degrees(np.abs(a[f"{axis}.beta_true"] - b[f"{axis}.beta_true"]).max()) < 0.005


def test_seeded_determinism():
    kw = dict(experiment="step", duration=2.0, progress=False)
    a, b, c = sh.simulate(seed=11, **kw), sh.simulate(seed=11, **kw), sh.simulate(seed=12, **kw)
    assert a.keys() == b.keys()
    for k in a.keys():
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert not np.array_equal(a["pitch.i_meas_1_raw"], c["pitch.i_meas_1_raw"])
    assert not np.array_equal(a["pitch.d_nozzle"], c["pitch.d_nozzle"])
