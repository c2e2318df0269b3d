"""Parameter identification from bench logs (paper Section 6.1.2): the
closed current loop of Eq. (2) and the mechanical assembly of Eq. (4).

Both estimators are output-error fits (``scipy.optimize.least_squares``):
the model is simulated from the logged input, exactly discretised (ZOH on
the log grid, the demand being constant over each row), and the
parameters (in log scale, so every estimate stays positive) minimise the
noise-normalised output error. The uncertainty of each estimate is the
Gauss-Newton one at the optimum, ``cov = s^2 (J^T J)^-1``, ``s^2`` the
residual variance, so it assumes white residuals (a lower bound when they
are coloured). ``NRMSE = ||y - y_model|| / ||y - mean(y)||``.

* :func:`identify_current_loop` - Eq. (2),
  ``i/i_ref = (K_p s + K_i) / (L_m s^2 + (R_m + K_p) s + K_i)``. The data
  fix three numbers (the zero ``K_i/K_p`` and the two poles); Eq. (2) has
  four parameters, so one is a free scale: ``K_p`` is held at its prior
  value and ``L_m, R_m, K_i`` are estimated, with an offset of the current
  sensor. Input: the commanded demand (``i_cmd``; read-back ``i_ref_raw``
  if absent); output ``i_meas_1_raw`` at the 2 kHz log rate.
* :func:`identify_mechanical` - Eq. (4) with a Coulomb friction torque
  ``T_c tanh(theta_dot_meas / w_c)`` (the measured encoder speed sets its
  sign: prediction-error style, so stick phases do not make the simulated
  model stick or slip), a potentiometer offset and an IMU offset. Input the
  demand, outputs the encoder angle ``theta``, the potentiometer
  ``y_a_raw`` (nozzle side: ``L_a beta``) and the IMU ``beta``. The torque
  scale is not identifiable from a current input (scaling ``eta k_t,
  eta J_a, eta b_a, k_s, d_s, J_e, b_e, k_e`` together gives the same
  outputs), so ``k_t`` (datasheet), ``L_g`` (screw lead) and ``k_e``
  (``m g l_cg`` from the mass properties) are fixed; the rest is estimated.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import signal
from scipy.optimize import least_squares

from .config import AXIS_PARAMETERS


class IdentificationError(ValueError):
    """A log that cannot be used for an identification; the message says why."""


@dataclass(frozen=True)
class Estimate:
    """One parameter: ``value`` (SI), ``std`` (1 sigma, SI; 0 if fixed),
    ``fixed`` and why (``note``)."""

    name: str
    value: float
    std: float
    unit: str
    fixed: bool = False
    note: str = ""

    @property
    def rel_std(self):
        return self.std / abs(self.value) if self.value else math.inf


@dataclass
class Identification:
    """Result of one estimator on one log.

    ``estimates``: model parameters (:class:`Estimate`, fixed ones included);
    ``nuisance``: offsets/friction estimated alongside; ``nrmse`` per output;
    ``identifiability``: text findings; ``correlation``: (names, matrix) of
    the free parameters; ``time``, ``measured``, ``simulated``: the fit, per
    output, for plots; ``source``: log name; ``experiment``; ``axis``.
    """

    experiment: str
    axis: str
    source: str
    estimates: dict
    nuisance: dict
    nrmse: dict
    identifiability: list
    correlation: tuple
    time: np.ndarray
    measured: dict
    simulated: dict
    cost_evaluations: int = 0
    extra: dict = field(default_factory=dict)

    def values(self):
        return {k: e.value for k, e in self.estimates.items()}


# --- log access ----------------------------------------------------------------

def column(log, name, where):
    """Column ``name`` of ``log`` as float array; clear error if missing/NaN."""
    cols = getattr(log, "columns", None)
    names = list(cols) if cols is not None else list(log.keys())
    if name not in names:
        raise IdentificationError(f"{where}: missing column '{name}' (log has {len(names)} columns)")
    x = np.asarray(log[name], float)
    bad = ~np.isfinite(x)
    if bad.any():
        k = int(np.argmax(bad))
        raise IdentificationError(f"{where}: column '{name}' has {int(bad.sum())} non-finite value(s), "
                                  f"first at row {k}")
    return x


def _first_column(log, names, where):
    cols = set(getattr(log, "columns", None) or log.keys())
    for n in names:
        if n in cols:
            return n, column(log, n, where)
    raise IdentificationError(f"{where}: missing column: need one of {names}")


def _time(log, where, min_rows, min_duration):
    t = column(log, "time", where)
    if t.size < min_rows or (t[-1] - t[0]) < min_duration:
        raise IdentificationError(f"{where}: log too short: {t.size} rows, "
                                  f"{(t[-1] - t[0]) if t.size else 0:.3f} s; need at least "
                                  f"{min_duration} s and {min_rows} rows")
    dt = np.diff(t)
    if np.any(dt <= 0) or np.ptp(dt) > 1e-6 * dt.mean() + 1e-9:
        raise IdentificationError(f"{where}: column 'time' is not uniformly increasing")
    return t, float(dt.mean())


def _need_excitation(x, name, where, min_std, what):
    if np.std(x) < min_std:
        raise IdentificationError(f"{where}: no excitation: '{name}' varies by {np.std(x):.3g} (std), "
                                  f"need at least {min_std:g} ({what})")


# --- the fit and its statistics ---------------------------------------------------

def fit_output_error(residual, names, prior, jac="2-point"):
    """Minimise ``residual(p)`` over ``p = log(parameters / prior)``.

    Returns ``(values, rel_std, corr, sol)``: values, 1-sigma relative
    standard deviations (``std(log p)``), correlation matrix, the scipy result.
    """
    prior = np.asarray(prior, float)
    sol = least_squares(lambda q: residual(prior * np.exp(q)), np.zeros(len(names)), jac=jac,
                        method="trf", x_scale=1.0, xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200)
    J = sol.jac
    dof = max(1, sol.fun.size - len(names))
    s2 = float(sol.fun @ sol.fun) / dof
    JtJ = J.T @ J
    cov = s2 * np.linalg.pinv(JtJ)
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    corr = cov / np.outer(np.where(sd > 0, sd, 1), np.where(sd > 0, sd, 1))
    return prior * np.exp(sol.x), sd, corr, sol


def identifiability_findings(names, rel_std, corr, threshold_rel=0.05, threshold_corr=0.98):
    """Text findings: poorly determined parameters and nearly inseparable pairs."""
    out = []
    for n, r in zip(names, rel_std):
        if r > threshold_rel:
            out.append(f"{n}: poorly determined by this log (1-sigma {100 * r:.1f} % > "
                       f"{100 * threshold_rel:.0f} %)")
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            if abs(corr[i, j]) > threshold_corr:
                out.append(f"{names[i]} and {names[j]}: correlation {corr[i, j]:+.3f}: the data "
                           f"separate them poorly (mostly their {'ratio' if corr[i, j] > 0 else 'product'})")
    return out


def nrmse(y, yhat):
    d = y - np.mean(y)
    return float(np.linalg.norm(y - yhat) / max(np.linalg.norm(d), 1e-300))


# --- current loop (Eq. 2) -----------------------------------------------------------

def current_loop_response(u, dt, L_m, R_m, K_p, K_i):
    """Eq. (2) response to demand samples ``u`` held over each ``dt`` (ZOH):
    ``y[k]`` is the current at ``t_k``, reading ``u[0..k-1]``."""
    nd, dd, _ = signal.cont2discrete(([K_p, K_i], [L_m, R_m + K_p, K_i]), dt, method="zoh")
    return signal.lfilter(nd.ravel(), dd, u)


def identify_current_loop(log, axis="pitch", prior=None, source="log", breakaway_a=1.0,
                          fixed=("K_p",)):
    """Identify Eq. (2) from a current-loop test log (loops open, demand below
    the static-friction breakaway ``breakaway_a``). ``prior``: parameter
    values to start from (and to take the fixed ``K_p`` from); by default the
    built-in configuration's."""
    where = f"{source} (current-loop test, axis {axis})"
    prior = dict(prior or _default_prior(axis))
    t, dt = _time(log, where, 200, 0.1)
    uname, u = _first_column(log, [f"{axis}.i_cmd", f"{axis}.i_ref_raw"], where)
    y = column(log, f"{axis}.i_meas_1_raw", where)
    _need_excitation(u, uname, where, 0.05, "a current demand of at least ~0.1 A peak-to-peak")
    if np.max(np.abs(u)) > breakaway_a:
        raise IdentificationError(f"{where}: demand reaches {np.max(np.abs(u)):.2f} A, above the "
                                  f"{breakaway_a} A static-friction breakaway: the EMA moves and back-EMF "
                                  "enters (Eq. 1); use a smaller demand")
    free = [n for n in ("L_m", "R_m", "K_i", "K_p") if n not in fixed]
    fixed_vals = {n: prior[n] for n in ("L_m", "R_m", "K_p", "K_i") if n in fixed}
    sig = max(np.std(y - np.convolve(y, np.ones(3) / 3, "same")), 1e-3 * np.std(y))

    def model(v):
        p = dict(fixed_vals, **dict(zip(free, v[:-1])))
        return current_loop_response(u, dt, p["L_m"], p["R_m"], p["K_p"], p["K_i"]) + (v[-1] - 1.0)

    def residual(v):
        return (model(v) - y) / sig

    # offset parameterised as (1 + bias) so that the log-scale fit stays positive
    bias0 = float(np.mean(y - u))
    vals, sd, corr, sol = fit_output_error(residual, free + ["offset"],
                                           [prior[n] for n in free] + [1.0 + bias0])
    yhat = model(vals)
    # the offset's std in A: d(offset) = (1 + bias) d(log)
    est = {}
    for n in ("L_m", "R_m", "K_p", "K_i"):
        if n in free:
            k = free.index(n)
            est[n] = Estimate(n, float(vals[k]), float(vals[k] * sd[k]), AXIS_PARAMETERS[n])
        else:
            est[n] = Estimate(n, float(fixed_vals[n]), 0.0, AXIS_PARAMETERS[n], True,
                              "fixed: Eq. (2) is invariant to scaling L_m, R_m, K_p, K_i together; "
                              "held at the prior (drive) value")
    bias = vals[-1] - 1.0
    nuis = {"i_meas_1 offset": Estimate("i_meas_1 offset", float(bias), float(vals[-1] * sd[-1]), "A")}
    find = identifiability_findings(free, sd[:-1], corr[:-1, :-1])
    den = [est["L_m"].value, est["R_m"].value + est["K_p"].value, est["K_i"].value]
    poles = np.roots(den)
    find.insert(0, "identified: the zero -K_i/K_p = "
                f"{-est['K_i'].value / est['K_p'].value:.0f} rad/s and the poles "
                + ", ".join(f"{p.real:.0f}{p.imag:+.0f}j" if abs(p.imag) > 1e-9 else f"{p.real:.0f}"
                            for p in poles) + " rad/s; L_m, R_m, K_i given K_p")
    return Identification("current_loop", axis, source, est, nuis, {"i_meas_1": nrmse(y, yhat)}, find,
                          (free, corr[:-1, :-1]), t, {"i_meas_1": y, uname: u}, {"i_meas_1": yhat},
                          sol.nfev, {"input": uname, "poles": poles})


def _default_prior(axis):
    from .config import load_config

    cfg = load_config()
    return cfg.axes.get(axis) or next(iter(cfg.axes.values()))


# --- mechanical assembly (Eq. 4) ----------------------------------------------------

MECHANICAL_FREE = ("J_a", "b_a", "eta", "k_s", "d_s", "L_a", "J_e", "b_e")
MECHANICAL_FIXED = {
    "k_t": "fixed (motor datasheet): with a current input only the ratios to the torque "
           "constant are identifiable (k_t and J_a enter as J_a/k_t)",
    "L_g": "fixed (screw lead, machined): sets the stroke per motor radian",
    "k_e": "fixed (m g l_cg from the mass properties): scaling eta k_t, eta J_a, eta b_a, k_s, "
           "d_s, J_e, b_e, k_e together leaves every output unchanged, so one load-side value "
           "must be known",
}


def mechanical_state_space(p):
    """Eq. (4) in ``x = [theta_dot, theta, beta_dot, beta]`` with inputs
    ``[i_ref (A), T (N m, friction torque on the motor, sign as a load)]``."""
    Ja, ba, Lg, eta, ks, ds, La, Je, be, ke, kt = (p[n] for n in (
        "J_a", "b_a", "L_g", "eta", "k_s", "d_s", "L_a", "J_e", "b_e", "k_e", "k_t"))
    A = np.array([
        [-(ba + ds * Lg**2 / eta) / Ja, -ks * Lg**2 / eta / Ja, Lg * ds * La / eta / Ja, Lg * ks * La / eta / Ja],
        [1.0, 0.0, 0.0, 0.0],
        [ds * La * Lg / Je, ks * La * Lg / Je, -(be + La**2 * ds) / Je, -(ke + La**2 * ks) / Je],
        [0.0, 0.0, 1.0, 0.0]])
    B = np.array([[kt / Ja, -1.0 / Ja], [0, 0], [0, 0], [0, 0]])
    return A, B


def _lti_response(A, B, C, u, dt):
    """ZOH response of (A, B, C) to inputs u (n, m) from rest: (n, p) outputs,
    one lfilter per input-output pair (the demand is constant over a row)."""
    Ad, Bd, Cd, _, _ = signal.cont2discrete((A, B, C, np.zeros((C.shape[0], B.shape[1]))), dt, method="zoh")
    y = np.zeros((u.shape[0], C.shape[0]))
    for j in range(B.shape[1]):
        num, den = signal.ss2tf(Ad, Bd, Cd, np.zeros((C.shape[0], B.shape[1])), input=j)
        for i in range(C.shape[0]):
            y[:, i] += signal.lfilter(num[i], den, u[:, j])
    return y


def identify_mechanical(log, axis="pitch", prior=None, source="log", known=None,
                        coulomb_speed=0.5):
    """Identify Eq. (4) from a mechanical test log (loops open, demand above
    breakaway). ``prior``: starting values and the fixed ``k_t, L_g, k_e``
    (default the built-in configuration); ``known``: values to fix instead
    (e.g. ``{"k_e": m g l}``); ``coulomb_speed``: rad/s of the tanh that
    smooths the measured-speed sign of the Coulomb term."""
    where = f"{source} (mechanical test, axis {axis})"
    prior = dict(prior or _default_prior(axis))
    prior.update(known or {})
    t, dt = _time(log, where, 1000, 0.5)
    uname, u = _first_column(log, [f"{axis}.i_cmd", f"{axis}.i_ref_raw"], where)
    theta = column(log, f"{axis}.theta", where)
    y_pot = column(log, f"{axis}.y_a_raw", where)
    beta = column(log, f"{axis}.beta", where)
    _need_excitation(u, uname, where, 0.3, "current pulses of ~1.5-3 A")
    _need_excitation(theta, f"{axis}.theta", where, 0.05, "the EMA must move: demand above the ~1 A breakaway")
    # measured speed (central difference of the encoder angle over 5 ms): sets the friction's sign
    w = max(1, int(round(2.5e-3 / dt)))
    speed = np.zeros_like(theta)
    speed[w:-w] = (theta[2 * w:] - theta[:-2 * w]) / (2 * w * dt)
    fric_sign = np.tanh(speed / coulomb_speed)
    uu = np.stack([u, fric_sign], axis=1)
    scales = {"theta": max(np.std(theta), 1e-9), "y_a": max(np.std(y_pot), 1e-12),
              "beta": max(np.std(beta), 1e-12)}
    free = list(MECHANICAL_FREE)
    names = free + ["T_c", "pot_offset", "imu_offset"]
    x0 = [prior[n] for n in free] + [0.75 * prior["k_t"], 1.0, 1.0]
    off_scale = {"pot_offset": scales["y_a"], "imu_offset": scales["beta"]}

    def model(v):
        p = dict(prior, **dict(zip(free, v[:len(free)])))
        A, B = mechanical_state_space(p)
        Bt = B * np.array([1.0, v[len(free)]])
        C = np.array([[0, 1.0, 0, 0], [0, 0, 0, p["L_a"]], [0, 0, 0, 1.0]])
        y = _lti_response(A, Bt, C, uu, dt)
        y[:, 1] += (v[-2] - 1.0) * off_scale["pot_offset"]
        y[:, 2] += (v[-1] - 1.0) * off_scale["imu_offset"]
        return y

    meas = np.stack([theta, y_pot, beta], axis=1)
    # offsets start from the data's means at rest (first 0.1 s)
    rest = t - t[0] < 0.1
    x0[-2] = 1.0 + np.mean(y_pot[rest]) / off_scale["pot_offset"]
    x0[-1] = 1.0 + np.mean(beta[rest]) / off_scale["imu_offset"]
    # noise level per output from the data's high-pass content, at least 5 % of its spread
    sig = np.array([scales["theta"], scales["y_a"], scales["beta"]])

    def residual(v):
        return ((model(v) - meas) / sig).ravel(order="F")

    vals, sd, corr, sol = fit_output_error(residual, names, x0)
    yhat = model(vals)
    est = {}
    for n in AXIS_PARAMETERS:
        if n in ("L_m", "R_m", "K_p", "K_i"):
            continue
        if n in free:
            k = free.index(n)
            est[n] = Estimate(n, float(vals[k]), float(vals[k] * sd[k]), AXIS_PARAMETERS[n])
        else:
            est[n] = Estimate(n, float(prior[n]), 0.0, AXIS_PARAMETERS[n], True,
                              MECHANICAL_FIXED.get(n, "fixed at the prior"))
    k = len(free)
    nuis = {"T_c (Coulomb)": Estimate("T_c", float(vals[k]), float(vals[k] * sd[k]), "N m",
                                      note=f"= {vals[k] / prior['k_t']:.3f} A of motor current"),
            "y_a offset": Estimate("y_a offset", float((vals[k + 1] - 1) * off_scale["pot_offset"]),
                                   float(vals[k + 1] * sd[k + 1] * off_scale["pot_offset"]), "m"),
            "beta offset": Estimate("beta offset", float((vals[k + 2] - 1) * off_scale["imu_offset"]),
                                    float(vals[k + 2] * sd[k + 2] * off_scale["imu_offset"]), "rad")}
    find = identifiability_findings(free, sd[:k], corr[:k, :k])
    outs = ("theta", "y_a", "beta")
    return Identification("mechanical", axis, source, est, nuis,
                          {o: nrmse(meas[:, i], yhat[:, i]) for i, o in enumerate(outs)}, find,
                          (free, corr[:k, :k]), t, {o: meas[:, i] for i, o in enumerate(outs)} | {uname: u},
                          {o: yhat[:, i] for i, o in enumerate(outs)}, sol.nfev, {"input": uname})
