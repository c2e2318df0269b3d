"""The linearised simulator against the paper's synthesis models.

References are written here from the paper's equations (Eq. 2 for the
closed current loop; Eq. 4 for the mechanical assembly, with the physical
sign convention F = k_s (L_g theta - L_a beta) + d_s (...)), not taken from
codegen.  Findings, asserted below:

* current loop: the drive's physical PI + sensing filter on R = 0.316 Ohm,
  L = 0.08 mH is third order, yet without back-EMF (Eq. 2's assumption)
  within 2.5 % / 1.5 deg of the identified second-order Eq. (2) from 1 to
  5000 rad/s.  With back-EMF, at rest (EMA stuck, as in the paper's
  identification) it stays within 1 % below 300 rad/s and 10 % / 5 deg up
  to 5000 rad/s;
* mechanics with the synthesis parameters put into the simulator (friction
  off, eta = 1, m g l = k_e) and no back-EMF: Eq. (4) fed by Eq. (2)
  matches within 2 % / 1.5 deg from 1 to 3000 rad/s; Eq. (4) alone
  (i = i_ref) only below ~200 rad/s: above, the current loop's lag is what
  Eq. (4) leaves out.  The back-EMF that Eqs. (1)-(2) neglect is the main
  physical difference: up to ~20 % around the motor/link resonance
  (300-1500 rad/s), under 2 % below 200 rad/s;
* the default true bench differs from the identified model by ~10-15 % in
  low-frequency gain: Eq. (4) reflects the link through L_g^2/eta whatever
  the power direction, the physical screw is lossless at zero power; plus
  the few-percent parameter errors;
* friction is the nonlinear part no linear model holds: linearised at rest
  the EMA is stuck in presliding and its low-frequency angle response
  collapses.
"""
import numpy as np
import pytest

import sim_harness as sh
from sim_harness.sim.plant import build_plant

W_PS = np.logspace(0, np.log10(5000), 120)
W_MA = np.logspace(0, np.log10(3000), 120)
NO_FRICTION = {f"axes.{a}.bench.{k}": 0.0 for a in ("pitch", "yaw")
               for k in ("friction_static_a", "friction_coulomb_a")}


def eq2(cfg, axis, w):
    """Closed current loop of Eq. (2), identified parameters."""
    p = lambda n: cfg.identified(axis, n)
    s = 1j * w
    return (p("K_p") * s + p("K_i")) / (p("L_m") * s ** 2 + (p("R_m") + p("K_p")) * s + p("K_i"))


def eq4(cfg, axis, w):
    """Eq. (4): (theta, beta) per unit motor current, states [thd, th, bd, b]."""
    p = lambda n: cfg.identified(axis, n)
    Ja, Je, Lg, La, eta = p("J_a"), p("J_e"), p("L_g"), p("L_a"), p("eta")
    ks, ds = p("k_s"), p("d_s")
    A = np.array([
        [(-p("b_a") - ds * Lg ** 2 / eta) / Ja, -ks * Lg ** 2 / (eta * Ja), Lg * ds * La / (eta * Ja), Lg * ks * La / (eta * Ja)],
        [1, 0, 0, 0],
        [ds * La * Lg / Je, ks * La * Lg / Je, -(p("b_e") + La ** 2 * ds) / Je, -(p("k_e") + La ** 2 * ks) / Je],
        [0, 0, 1, 0]])
    B = np.array([p("k_t") / Ja, 0, 0, 0])
    return _freqresp(A, B, [1, 3], w)


def _freqresp(A, B, outputs, w):
    n = A.shape[0]
    return np.array([np.linalg.solve(1j * wk * np.eye(n) - A, B)[outputs] for wk in w])


def simulator_response(cfg, axis, outputs, w):
    """Linearise the simulator (current mode, at rest) from the current demand."""
    plant = build_plant(cfg, modes={a: "current" for a in cfg.axes})
    x0 = np.zeros(2 * plant.n_states)
    u0 = plant.inputs()
    k = cfg.axes.index(axis)
    A, B = plant.linearise(x0, u0, [k * plant.kernel.input_width + 1])
    idx = [plant.state_index(axis, o) for o in outputs]
    return _freqresp(A, B[:, 0], idx, w)


def identified_bench(cfg):
    """Overrides that put the synthesis parameters into the simulator's bench."""
    ov = dict(NO_FRICTION)
    for axis in cfg.axes:
        for n in ("k_t", "J_a", "b_a", "L_g", "k_s", "d_s", "L_a", "J_e", "b_e"):
            ov[f"axes.{axis}.bench.{n}"] = cfg.identified(axis, n)
        ov[f"axes.{axis}.bench.k_b"] = cfg.identified(axis, "k_t")
        ov[f"axes.{axis}.bench.eta"] = 1.0
    l = cfg.get("simulator.gimbal.cog_distance_m")
    g = cfg.get("simulator.gimbal.gravity_m_s2")
    ov["simulator.gimbal.engine_mass_kg"] = cfg.identified("pitch", "k_e") / (g * l)
    return ov


def rel_err(a, b):
    return np.abs(a / b - 1)


NO_BACK_EMF = {f"axes.{a}.bench.k_b": 0.0 for a in ("pitch", "yaw")}


@pytest.mark.parametrize("axis", ["pitch", "yaw"])
def test_current_loop_matches_identified_eq2(axis):
    cfg = sh.load_config()
    H_id = eq2(cfg, axis, W_PS)
    H = simulator_response(sh.load_config(overrides=NO_BACK_EMF), axis, ["i"], W_PS)[:, 0]
    assert rel_err(np.abs(H), np.abs(H_id)).max() < 0.025
    assert np.degrees(np.abs(np.angle(H / H_id))).max() < 1.5
    assert abs(H[0]) == pytest.approx(1.0, abs=0.001)   # unit DC gain
    H = simulator_response(cfg, axis, ["i"], W_PS)[:, 0]  # with back-EMF, EMA stuck in presliding
    assert rel_err(np.abs(H[W_PS < 300]), np.abs(H_id[W_PS < 300])).max() < 0.01
    assert rel_err(np.abs(H), np.abs(H_id)).max() < 0.10
    assert np.degrees(np.abs(np.angle(H / H_id))).max() < 5.0


@pytest.mark.parametrize("axis", ["pitch", "yaw"])
def test_mechanics_match_eq4_with_the_same_parameters(axis):
    cfg0 = sh.load_config()
    cfg_id = sh.load_config(overrides={f"axes.{a}.identified.eta": 1.0 for a in cfg0.axes})
    G = eq4(cfg_id, axis, W_MA)
    cascade = G * eq2(cfg_id, axis, W_MA)[:, None]
    H = simulator_response(sh.load_config(overrides={**identified_bench(cfg0), **NO_BACK_EMF}),
                           axis, ["theta", "beta"], W_MA)
    assert rel_err(np.abs(H), np.abs(cascade)).max() < 0.02
    assert np.degrees(np.abs(np.angle(H / cascade))).max() < 1.5
    # Eq. (4) alone assumes i = i_ref: fine at low frequency, wrong above the current loop's band
    low, high = W_MA < 200, W_MA > 1500
    assert rel_err(np.abs(H[low]), np.abs(G[low])).max() < 0.01
    assert np.degrees(np.abs(np.angle(H[high] / G[high]))).min() > 20
    # back-EMF: small below 200 rad/s, largest around the motor/link resonance
    H = simulator_response(sh.load_config(overrides=identified_bench(cfg0)), axis, ["theta", "beta"], W_MA)
    err = rel_err(np.abs(H), np.abs(cascade)).max(axis=1)
    assert err[low].max() < 0.02
    assert err.max() > 0.05
    assert 300 < W_MA[np.argmax(err)] < 1500


def test_true_bench_shows_identification_errors():
    """Default true bench vs the identified model: a low-frequency gain error
    of some 10 % (Eq. 4 reflects the link through L_g^2/eta in both power
    directions; the physical screw is lossless at zero power, plus the few
    percent parameter errors), never a different system."""
    cfg = sh.load_config(overrides=NO_FRICTION)
    H = simulator_response(cfg, "pitch", ["theta", "beta"], W_MA)
    ref = eq4(cfg, "pitch", W_MA) * eq2(cfg, "pitch", W_MA)[:, None]
    err = rel_err(np.abs(H), np.abs(ref))
    assert 0.03 < err[W_MA < 100].max() < 0.25
    assert err.max() < 0.5


def test_friction_is_what_the_linear_models_miss():
    cfg = sh.load_config()
    stuck = simulator_response(cfg, "pitch", ["theta"], W_MA[:1])[0, 0]
    free = simulator_response(sh.load_config(overrides=NO_FRICTION), "pitch", ["theta"], W_MA[:1])[0, 0]
    assert abs(stuck) < 0.1 * abs(free)
