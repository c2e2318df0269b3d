"""The linear simulation of a user's model (codegen.fdi.simulation): the
closed loop that keeps runaway modes bounded and leaves the others alone,
the excitation sized from ranges and gains, sensor noise per output."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import cont2discrete

from codegen.config.model import SimulationSettings
from codegen.fdi.model_file import parse_model
from codegen.fdi.simulation import (BAND, LOOP_RATE, excitation_peaks, sampled_plant, stabilising_gain)
from tvcfdi.model_firmware import Runs

RHO = math.exp(-2 * math.pi * LOOP_RATE)


def test_the_loop_moves_integrators_and_unstable_poles_and_leaves_the_rest():
    """A double integrator, an unstable pole, a lightly damped fast mode and an
    unstable mode no control reaches: the first two go to rho^2 / conj(z), the
    last two keep their poles."""
    w, zeta = 300.0, 0.001
    A = np.zeros((6, 6))
    A[0, 1] = 1.0                                   # x1' = x2, x2' = u: a rigid body
    A[2, 2] = 2.0                                   # unstable, reached by u
    A[3, 4], A[4, 3], A[4, 4] = 1.0, -w * w, -2 * zeta * w     # lightly damped, reached by u
    A[5, 5] = 0.5                                   # unstable, not reached
    B = np.array([[0.0], [1.0], [1.0], [0.0], [1.0], [0.0]])
    Ts = 1e-3
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(6), np.zeros((6, 1))), Ts, method="zoh")
    K = stabilising_gain(Ad, Bd, RHO)
    closed = np.sort_complex(np.linalg.eigvals(Ad - Bd @ K))
    kept = np.exp(np.linalg.eigvals(A[3:5, 3:5]) * Ts).tolist() + [math.exp(0.5 * Ts)]
    moved = [RHO**2, RHO**2, RHO**2 / math.exp(2 * Ts)]
    want = np.sort_complex(np.array(kept + moved, complex))
    assert np.allclose(closed, want, atol=1e-6), (closed, want)
    assert np.allclose(K[:, 5], 0.0)                # the unreached mode is not fed back


MOTOR = {
    "model": {"name": "servo"},
    "parameters": {"J": 5e-5, "b": 1e-4, "k_t": 0.05},
    "states": {"theta": {"derivative": "omega"}, "omega": {"derivative": "(k_t*(u + f_a) - b*omega - T_L)/J"}},
    "controls": {"u": {"unit": "A"}},
    "disturbances": {"T_L": {"unit": "N m"}},
    "faults": {"f_a": {}, "f_t": {}},
    "outputs": {"theta_m": {"equation": "theta + f_t"}, "omega_m": {"equation": "omega"}},
}


def test_a_rigid_body_stays_bounded_under_a_constant_actuator_fault():
    model = parse_model(MOTOR, "servo.toml")
    n, Ts = 40_000, 1e-3
    f = np.zeros((n, 2))
    f[n // 2:, 0] = 1.0
    e, d = np.zeros((n, 1)), np.zeros((n, 1))
    opened = sampled_plant(model, Ts, closed_loop=False).run(e, d, f)
    closed = sampled_plant(model, Ts).run(e, d, f)
    assert np.abs(opened.y[:, 0]).max() > 9e3                 # 500 rad/s for 20 s: ~1e4 rad
    assert np.abs(closed.y[:, 0]).max() < 0.05 * np.abs(opened.y[:, 0]).max()   # held: an offset, not a ramp
    assert abs(closed.y[-1, 0] - closed.y[-2000, 0]) < 1e-6 * max(1.0, abs(closed.y[-1, 0]))   # settled
    assert closed.u[-1, 0] == pytest.approx(-1.0, abs=1e-3)     # the loop's u cancels the actuator fault


def test_disturbances_are_sized_from_the_gains_and_controls_from_their_ranges():
    """A 0.05 N m/A motor excited at 1 A: its load torque is excited at half
    what the current moves, 0.025 N m (was 1 N m); a range sets a control's peak."""
    model = parse_model(MOTOR, "servo.toml")
    peaks = excitation_peaks(sampled_plant(model, 1e-3))
    assert peaks["u"] == (1.0, "unit")
    assert peaks["T_L"][1] == "gains" and peaks["T_L"][0] == pytest.approx(0.025, rel=1e-3)
    ranged = dict(MOTOR, controls={"u": {"range": [-10.0, 6.0]}})
    peaks = excitation_peaks(sampled_plant(parse_model(ranged, "servo.toml"), 1e-3), {"T_L": 0.3})
    assert peaks == {"u": (4.0, "range"), "T_L": (0.3, "configured")}


STATIC = {"model": {"name": "static"}, "controls": {"u": {}}, "disturbances": {"d": {}},
          "faults": {"f": {}}, "outputs": {"y": {"equation": "2*u + d/10 + f", "range": [-1.0, 1.0]}}}


def _settings(**kw):
    return SimulationSettings(None, 0, kw.get("amplitude", {}), {}, kw.get("noise_sigma", {}))


def test_output_ranges_scale_the_derived_peaks_and_noise_reaches_an_output():
    model = parse_model(STATIC, "static.toml")
    plant = sampled_plant(model, 1e-3)
    assert excitation_peaks(plant)["d"][0] == pytest.approx(10.0)       # 0.5 x (2 x 1) / 0.1
    runs = Runs(plant, 4000, 2000, _settings())
    assert runs.scaled[1] == "y" and np.abs(runs.free.y).max() == pytest.approx(0.5, rel=1e-9)
    noisy = Runs(plant, 4000, 2000, _settings(noise_sigma={"y": 0.01}))
    v = noisy.free.y[:, 0] - (noisy.free.u @ [2.0] + noisy.free.d @ [0.1])
    assert np.std(v) == pytest.approx(0.01, rel=0.05) and np.allclose(v, noisy.free.v[:, 0], atol=1e-12)
    assert BAND[0] < BAND[1]
