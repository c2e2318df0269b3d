"""Linear simulation of an :class:`~codegen.fdi.model.FDIModel` itself: the
test bench of a user's model, as the Fly Safe twin is the bench of the TVC.

The model's state space ``x' = A x + Bu u + Bd d + Bf f + Bw w``,
``y = C x + Du u + Dd d + Df f + Dw w + v`` at its parameter values, inputs
held over each sample (zero-order hold), discretised exactly
(``scipy.signal.cont2discrete``, method ``zoh``): the sampled outputs equal
those of the continuous plant driven by the held inputs, so what a residual
shows beyond the fault is its own discretisation, nothing of the simulator.
``v`` is white sensor noise per output.

**Closed loop.** A plant is rarely run open loop: a servo drive's rigid-body
mode (an integrator) or an unstable plant, driven by an excitation or by a
constant actuator fault, runs away (angles of thousands of radians), and
float32 rounding of the growing readings then sets the residuals' fault-free
level. :func:`sampled_plant` closes a digital state feedback ``u = e - K x``
at the sample rate (``e`` the excitation) that moves only the modes slower
than 2 pi :data:`LOOP_RATE` x the rate in magnitude (integrators, slow real
poles) and the unstable ones; a lightly damped fast mode is left as it is.
It is the minimum-energy LQR with prescribed degree of stability: a pole
at ``z`` outside the circle ``|z| = rho`` goes to ``rho^2 / conj(z)``, so an
integrator lands at ``-2 pi LOOP_RATE x rate`` rad/s, the lowest excitation
frequency; the other modes are untouched. A mode the controls do not reach
stays as it is. The residuals decouple the controls, so what they show is
the same in either loop; the loop only keeps every state bounded.

:func:`excitation` gives smooth, seeded multisines; :func:`excitation_peaks`
sizes them from the model's signal ranges or its gains; :func:`step_fault`
a fault that switches on at ``t0``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import sympy as sp
from scipy.linalg import schur, solve_discrete_are
from scipy.signal import cont2discrete

from codegen.fdi.errors import ModelError
from codegen.fdi.realisation import controllable_realisation

#: sines per excited signal, and the band they are drawn from (fraction of the
#: sample rate): slow enough for a 1 kHz filter bank, fast enough to move the plant
N_SINES = 4
BAND = (0.0005, 0.02)
#: the simulation's loop moves the modes slower than this fraction of the rate
#: (x 2 pi, rad/s per Hz of rate) to twice it: the bottom of :data:`BAND`
LOOP_RATE = BAND[0] / 2
#: share of a signal's range its excitation may use: a peak of this x (hi - lo)
RANGE_SHARE = 0.25
#: a disturbance moves no output more than this share of what the controls move it
DISTURBANCE_SHARE = 0.5


@dataclass(frozen=True)
class LinearRun:
    """``t`` (n,) s; ``y`` (n, p) outputs (sensor noise included); ``u`` (n, mu)
    the applied controls, ``d``, ``f``, ``w``: the held inputs; ``v`` (n, p)
    the sensor noise; all SI, in the model's signal order."""

    t: np.ndarray
    y: np.ndarray
    u: np.ndarray
    d: np.ndarray
    f: np.ndarray
    w: np.ndarray
    v: np.ndarray | None = None

    def inputs(self, model, names):
        """Columns ``names`` (outputs and controls of ``model``) as ``(n, len(names))``."""
        cols = {s.name: self.y[:, i] for i, s in enumerate(model.outputs)}
        cols.update({s.name: self.u[:, j] for j, s in enumerate(model.controls)})
        return np.column_stack([cols[n] for n in names]) if names else np.zeros((self.t.size, 0))


def _numeric(M, model, where):
    values = {sym: model.parameters[sym].value for sym in model.symbols}
    unset = [str(k) for k, v in values.items() if v is None]
    if unset:
        raise ModelError(f"model {model.name!r}: parameters {unset} have no value; a simulation needs them")
    try:
        return np.array(M.subs(values).evalf(), dtype=float).reshape(M.shape)
    except TypeError as exc:
        raise ModelError(f"model {model.name!r}: {where} is not numeric at the parameter values ({exc})") from None


def numeric_state_space(model):
    """``(A, B, C, D)`` float64 with ``B``/``D`` columns ``[u d f w]``; a
    descriptor model with a proper transfer matrix is simulated on the
    controllable realisation of that transfer matrix; an improper one
    (outputs responding to input derivatives) is refused."""
    if not model.is_proper:
        raise ModelError(
            f"model {model.name!r} is improper: [Gu Gd Gf] has a polynomial part of degree "
            f"{len(model.feedthrough)} (outputs respond to derivatives of the inputs), so it has "
            "no state-space realisation to simulate; a filter can still be synthesised for it")
    A, B, C, D = model.ss
    Bw, Dw = sp.zeros(A.shape[0], 0), sp.zeros(model.p, 0)
    if model.mw:
        if model._noise_ss is not None:
            Bw, Dw = model._noise_ss
        else:   # a transfer-matrix model: realise the noise columns beside the rest
            G = sp.Matrix.hstack(model.G, model.Gw)
            A, B, C, D = controllable_realisation(G, model.s)
            Bw, Dw = B[:, B.shape[1] - model.mw:], D[:, D.shape[1] - model.mw:]
            B, D = B[:, :B.shape[1] - model.mw], D[:, :D.shape[1] - model.mw]
    mats = [_numeric(M, model, name) for M, name in ((A, "A"), (B, "B"), (C, "C"), (D, "D"),
                                                       (Bw, "Bw"), (Dw, "Dw"))]
    A, B, C, D, Bw, Dw = mats
    return A, np.hstack([B, Bw]), C, np.hstack([D, Dw])


def stabilising_gain(Ad, Bu, radius):
    """``K`` (mu x n) for ``x+ = Ad x + Bu u``, ``u = -K x``: the slow modes
    that ``Bu`` reaches (unstable or marginal, ``|z| >= 1``, or slow,
    ``|ln z| < -ln radius``: integrators, slow real poles; not a lightly damped
    fast mode) go to ``radius^2 / conj(z)`` (the minimum-energy LQR of the
    system scaled by ``1/radius``); the others keep their poles (ordered real
    Schur form: only the slow block is fed back)."""
    n, mu = Bu.shape
    K = np.zeros((mu, n))
    if not n or not mu:
        return K
    rate = -math.log(radius)        # the loop's decay rate per sample: modes slower than it are moved
    slow_mode = lambda re, im: re * re + im * im >= 1 or (re or im) and abs(np.log(complex(re, im))) < rate
    T, Z, fast = schur(Ad, output="real", sort=lambda re, im: not slow_mode(re, im))
    if fast == n:
        return K
    slow, B2 = T[fast:, fast:], (Z.T @ Bu)[fast:]
    # the part of the slow block the controls reach (an orthonormal basis of its controllable subspace)
    ctrb = np.hstack([np.linalg.matrix_power(slow, k) @ B2 for k in range(slow.shape[0])])
    U, sv, _ = np.linalg.svd(ctrb)
    rank = int((sv > 1e-9 * max(sv.max(initial=0.0), 1e-300)).sum())
    if not rank:
        return K
    Vc = U[:, :rank]
    Ac, Bc = Vc.T @ slow @ Vc, Vc.T @ B2
    scale = np.abs(Bc).max() or 1.0          # balance B for the Riccati solve; K is rescaled below
    Bs = Bc / scale
    P = solve_discrete_are(Ac / radius, Bs / radius, 1e-12 * np.eye(rank), np.eye(mu))
    Kc = np.linalg.solve(np.eye(mu) + Bs.T @ P @ Bs / radius**2, Bs.T @ P @ Ac / radius**2) / scale
    return Kc @ Vc.T @ Z[:, fast:].T


@dataclass(frozen=True)
class SampledPlant:
    """The model sampled at ``Ts`` (ZOH, columns ``[u d f w]`` of ``Bd``/``D``)
    with the simulation's state feedback ``K`` (zeros: open loop)."""

    model: object
    Ts: float
    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    D: np.ndarray
    K: np.ndarray

    @property
    def closed(self):
        """True when the loop moves some mode (``K`` nonzero)."""
        return bool(np.any(self.K))

    @property
    def poles(self):
        """Continuous-time equivalents ``ln(z) / Ts`` (rad/s) of the loop's poles."""
        mu = self.model.mu
        Acl = self.Ad - self.Bd[:, :mu] @ self.K
        z = np.linalg.eigvals(Acl) if Acl.size else np.array([], complex)
        with np.errstate(divide="ignore"):
            return np.log(z.astype(complex)) / self.Ts

    def moved(self):
        """``(open-loop poles, closed-loop poles)`` (rad/s) of the modes the loop
        moved: those of the open loop it does not keep, and where they went."""
        with np.errstate(divide="ignore"):
            open_ = np.log(np.linalg.eigvals(self.Ad).astype(complex)) / self.Ts if self.Ad.size else np.array([])
        closed = self.poles
        near = lambda p, ps: ps.size and np.abs(ps - p).min() <= 1e-6 * max(1.0, abs(p))
        return ([p for p in open_ if not near(p, closed)], [p for p in closed if not near(p, open_)])

    @property
    def growth(self):
        """Largest real part (1/s) of :attr:`poles`; > 0 when an unstable mode is left (no control reaches it)."""
        p = self.poles
        return float(p.real.max()) if p.size else -math.inf

    def gains(self, freq):
        """``(p, mu + md)`` gain magnitudes from the excitation of each control
        (the loop's ``e``) and each disturbance to the outputs at ``freq`` (Hz)."""
        model = self.model
        m = model.mu + model.md
        z = np.exp(2j * math.pi * freq * self.Ts)
        Acl = self.Ad - self.Bd[:, :model.mu] @ self.K
        Ccl = self.C - self.D[:, :model.mu] @ self.K
        n = Acl.shape[0]
        G = self.D[:, :m].astype(complex)
        if n:
            G = G + Ccl @ np.linalg.solve(z * np.eye(n) - Acl, self.Bd[:, :m])
        return np.abs(G)

    def run(self, e, d, f, w=None, v=None):
        """The run for held excitation ``e`` of the controls (applied:
        ``u = e - K x``), disturbances ``d``, faults ``f``, noise inputs ``w``
        and sensor noise ``v`` (rows per sample): a :class:`LinearRun`,
        starting at rest (x = 0)."""
        model = self.model
        n = e.shape[0]
        w = np.zeros((n, model.mw)) if w is None else w
        v = np.zeros((n, model.p)) if v is None else v
        rest = np.hstack([d, f, w])
        if e.shape[1] + rest.shape[1] != self.Bd.shape[1]:
            raise ValueError(f"inputs have {e.shape[1] + rest.shape[1]} columns; the model takes {self.Bd.shape[1]}")
        states = self.Ad.shape[0]
        Bu, Br = self.Bd[:, :model.mu], self.Bd[:, model.mu:]
        A = self.Ad - Bu @ self.K                  # u = e - K x folded into the recursion
        W = e @ Bu.T + rest @ Br.T
        X = np.empty((n, states))
        x = np.zeros(states)
        for k in range(n if states else 0):
            X[k] = x
            x = A @ x + W[k]
        u = e - X @ self.K.T
        y = X @ self.C.T + np.hstack([u, rest]) @ self.D.T + v
        if not np.isfinite(y).all():
            raise ModelError(f"model {model.name!r}: the simulation diverged (unstable plant over too long a run)")
        return LinearRun(np.arange(n) * self.Ts, y, u, d, f, w, v)


def sampled_plant(model, Ts, closed_loop=True):
    """The :class:`SampledPlant` of ``model`` at ``Ts`` s; ``closed_loop``: with
    the state feedback of the module docstring (where the controls reach a
    mode slower than :data:`LOOP_RATE` x the rate)."""
    A, B, C, D = numeric_state_space(model)
    if A.shape[0]:
        Ad, Bd, _, _, _ = cont2discrete((A, B, C, D), Ts, method="zoh")
    else:
        Ad, Bd = A, B
    K = np.zeros((model.mu, A.shape[0]))
    if closed_loop and model.mu and A.shape[0]:
        K = stabilising_gain(Ad, Bd[:, :model.mu], math.exp(-2 * math.pi * LOOP_RATE))
    return SampledPlant(model, Ts, Ad, Bd, C, D, K)


def excitation(n, Ts, count, seed, amplitude=1.0):
    """``(n, count)`` smooth signals: per column :data:`N_SINES` sines of random
    frequency in :data:`BAND` x rate and random phase, scaled so that each
    column's peak is ``amplitude`` (a number or one per column)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * Ts
    out = np.zeros((n, count))
    amp = np.broadcast_to(np.asarray(amplitude, float), (count,))
    for j in range(count):
        freqs = rng.uniform(*BAND, N_SINES) / Ts
        phases = rng.uniform(0, 2 * np.pi, N_SINES)
        x = sum(np.sin(2 * np.pi * fr * t + ph) for fr, ph in zip(freqs, phases))
        peak = np.abs(x).max() if n else 1.0
        out[:, j] = amp[j] * x / (peak or 1.0)
    return out


def range_peak(signal):
    """The excitation peak a signal's ``range`` allows: :data:`RANGE_SHARE` x (hi - lo), else None."""
    return RANGE_SHARE * (signal.range[1] - signal.range[0]) if signal.range else None


def excitation_peaks(plant, given=None):
    """``{control or disturbance: (peak SI, rule)}`` of the excitation, each
    from ``given`` (the configuration), else its ``range``
    (:func:`range_peak`), else 1 for a control, and for a disturbance the
    peak that moves no output more than :data:`DISTURBANCE_SHARE` of what the
    controls' excitation moves it, by the loop's gains at the lowest
    excitation frequency (1 without controls or a path to compare)."""
    model, given = plant.model, dict(given or {})
    out = {}
    for s in model.controls:
        out[s.name] = ((given[s.name], "configured") if s.name in given else
                       (range_peak(s), "range") if s.range else (1.0, "unit"))
    if model.md:
        gains = plant.gains(BAND[0] / plant.Ts)
        reach = gains[:, :model.mu] @ np.array([out[s.name][0] for s in model.controls]) if model.mu else None
        for k, s in enumerate(model.disturbances):
            if s.name in given:
                out[s.name] = (given[s.name], "configured")
            elif s.range:
                out[s.name] = (range_peak(s), "range")
            else:
                g = gains[:, model.mu + k]
                ok = (g > 0) & (reach > 0) if reach is not None else np.zeros(g.shape, bool)
                out[s.name] = ((float(DISTURBANCE_SHARE * (reach[ok] / g[ok]).min()), "gains") if ok.any()
                               else (1.0, "unit"))
    return out


def step_fault(n, Ts, mf, index, size, t0):
    """``(n, mf)`` fault inputs: fault ``index`` steps to ``size`` at ``t0`` s, the others 0."""
    f = np.zeros((n, mf))
    if index is not None:
        f[np.arange(n) * Ts >= t0, index] = size
    return f
