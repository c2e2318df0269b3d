"""Linear simulation of an :class:`~codegen.fdi.model.FDIModel` itself: the
test bench of a user's model, as the Fly Safe twin is the bench of the TVC.

The model's state space ``x' = A x + Bu u + Bd d + Bf f + Bw w``,
``y = C x + Du u + Dd d + Df f + Dw w`` at its parameter values, inputs held
over each sample (zero-order hold), discretised exactly
(``scipy.signal.cont2discrete``, method ``zoh``): the sampled outputs equal
those of the continuous plant driven by the held inputs, so what a residual
shows beyond the fault is its own discretisation, nothing of the simulator.

:func:`excitation` gives smooth, seeded multisines for the controls and
disturbances; :func:`step_fault` a fault that switches on at ``t0``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp
from scipy.signal import cont2discrete

from codegen.fdi.errors import ModelError
from codegen.fdi.realisation import controllable_realisation

#: sines per excited signal, and the band they are drawn from (fraction of the
#: sample rate): slow enough for a 1 kHz filter bank, fast enough to move the plant
N_SINES = 4
BAND = (0.0005, 0.02)


@dataclass(frozen=True)
class LinearRun:
    """``t`` (n,) s; ``y`` (n, p) outputs; ``u`` (n, mu), ``d``, ``f``, ``w``:
    the held inputs, all SI, in the model's signal order."""

    t: np.ndarray
    y: np.ndarray
    u: np.ndarray
    d: np.ndarray
    f: np.ndarray
    w: np.ndarray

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


def unstable_rate(model):
    """Largest real part (1/s) of the model's poles; > 0 for an unstable plant."""
    A = numeric_state_space(model)[0]
    return float(np.linalg.eigvals(A).real.max()) if A.size else -np.inf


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


def step_fault(n, Ts, mf, index, size, t0):
    """``(n, mf)`` fault inputs: fault ``index`` steps to ``size`` at ``t0`` s, the others 0."""
    f = np.zeros((n, mf))
    if index is not None:
        f[np.arange(n) * Ts >= t0, index] = size
    return f


def simulate_linear(model, Ts, u, d, f, w=None):
    """Outputs of ``model`` for held inputs ``u, d, f, w`` (rows per sample): a
    :class:`LinearRun`; starts at rest (x = 0)."""
    A, B, C, D = numeric_state_space(model)
    n = u.shape[0]
    w = np.zeros((n, model.mw)) if w is None else w
    U = np.hstack([u, d, f, w])
    if U.shape[1] != B.shape[1]:
        raise ValueError(f"inputs have {U.shape[1]} columns; the model takes {B.shape[1]}")
    if A.shape[0]:
        Ad, Bd, _, _, _ = cont2discrete((A, B, C, D), Ts, method="zoh")
        x = np.zeros(A.shape[0])
        X = np.empty((n, A.shape[0]))
        for k in range(n):
            X[k] = x
            x = Ad @ x + Bd @ U[k]
        y = X @ C.T + U @ D.T
    else:
        y = U @ D.T
    if not np.isfinite(y).all():
        raise ModelError(f"model {model.name!r}: the simulation diverged (unstable plant over too long a run)")
    return LinearRun(np.arange(n) * Ts, y, u, d, f, w)
