"""Parameter identification from bench logs (paper Section 6.1.2): the
closed current loop of Eq. (2) and the nozzle side of Eq. (4).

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
  if absent); output ``i_meas_1_raw`` at the 2 kHz log rate; rows where the
  encoder shows the motor sliding are left out of the cost.
* :func:`identify_mechanical` - the nozzle side of Eq. (4) with the encoder
  angle as input: ``beta/theta = (c1 s + c0)/(s^2 + a1 s + a0)`` fitted to
  the potentiometer and the IMU (sensor scale, lag, delay and offsets as
  nuisances), free of the motor-side friction; ``k_s, d_s, b_e, L_g`` follow
  given ``k_e, L_a, J_e``. The motor side (``J_a, b_a, eta, k_t``) is not
  identified (docs/identification.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import signal
from scipy.optimize import least_squares

from codegen.config import AXIS_PARAMETERS, load_config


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
    keep, moved = _at_rest_rows(log, axis, dt, t.size, where)
    free = [n for n in ("L_m", "R_m", "K_i", "K_p") if n not in fixed]
    fixed_vals = {n: prior[n] for n in ("L_m", "R_m", "K_p", "K_i") if n in fixed}
    sig = max(np.std(y - np.convolve(y, np.ones(3) / 3, "same")), 1e-3 * np.std(y))

    def model(v):
        p = dict(fixed_vals, **dict(zip(free, v[:-1])))
        return current_loop_response(u, dt, p["L_m"], p["R_m"], p["K_p"], p["K_i"]) + (v[-1] - 1.0)

    def residual(v):
        return ((model(v) - y) / sig)[keep]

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
    if moved:
        find.append(f"the motor slid (encoder) in {moved} episode(s): {int((~keep).sum())} of {keep.size} "
                    "rows around them excluded from the fit (back-EMF, Eq. 1, is not in Eq. 2)")
    return Identification("current_loop", axis, source, est, nuis, {"i_meas_1": nrmse(y, yhat)}, find,
                          (free, corr[:-1, :-1]), t, {"i_meas_1": y, uname: u}, {"i_meas_1": yhat},
                          sol.nfev, {"input": uname, "poles": poles})


def _at_rest_rows(log, axis, dt, n, where, window_s=0.02, before_s=0.03, after_s=0.06):
    """Rows of a current-loop log where the motor is at rest: the encoder
    (``<axis>.counts``, else ``<axis>.theta``, if logged) spans less than two
    counts over every ``window_s`` within ``before_s`` before to ``after_s``
    after the row (one count of toggling is the rotor's presliding at the
    count boundary, Remark 7, not motion). A push on the nozzle can break the
    friction away during the test; while the motor slides, the back-EMF of
    Eq. (1) enters and Eq. (2) is not the loop. The model is still simulated
    over the whole log; only the cost skips those rows.
    Returns ``(mask, number of motion episodes)``."""
    from scipy.ndimage import maximum_filter1d, minimum_filter1d

    cols = set(getattr(log, "columns", None) or log.keys())
    name = next((c for c in (f"{axis}.counts", f"{axis}.theta") if c in cols), None)
    keep = np.ones(n, bool)
    if name is None:
        return keep, 0
    enc = column(log, name, where)
    steps = np.abs(np.diff(enc))
    steps = steps[steps > 0]
    if steps.size == 0:
        return keep, 0
    enc = np.rint(enc / steps.min())
    w = max(2, int(round(window_s / dt)))
    span = maximum_filter1d(enc, w) - minimum_filter1d(enc, w)
    moving = np.flatnonzero(span >= 2)
    if moving.size == 0:
        return keep, 0
    b, a = int(round(before_s / dt)) + w, int(round(after_s / dt)) + w
    delta = np.zeros(n + 1, int)
    np.add.at(delta, np.clip(moving - b, 0, n), 1)
    np.add.at(delta, np.clip(moving + a + 1, 0, n), -1)
    keep = np.cumsum(delta)[:n] == 0
    episodes = int(np.count_nonzero(np.diff(np.r_[True, keep].astype(int)) == -1))
    if keep.sum() < 200:
        raise IdentificationError(f"{where}: the motor slides during most of the current-loop test "
                                  f"({name}; {int(keep.sum())} rows at rest, need 200): the demand or the "
                                  "load breaks the static friction away")
    return keep, episodes


def _default_prior(axis):
    cfg = load_config()
    return cfg.axes.get(axis) or next(iter(cfg.axes.values()))


# --- mechanical assembly (Eq. 4): the nozzle side, encoder angle as input ------------

#: combinations of Eq. (4) that the residual filters use and the test fixes
#: (a0, c0 in 1/s^2, a1, c1 in 1/s; c0, c1 as rad of beta per rad of theta)
NOZZLE_COMBINATIONS = ("a0", "a1", "c0", "c1")
MECHANICAL_KNOWN = {
    "k_e": "held known (m g l_cg from the mass properties): the gravity stiffness is 0.15 % of "
           "a0 J_e, so the data cannot separate it from L_a^2 k_s",
    "L_a": "held known (lever arm, measured geometry): only L_a^2 k_s, L_a^2 d_s, L_a L_g k_s, "
           "L_a L_g d_s enter the nozzle equation",
    "J_e": "held known (mass properties): the nozzle equation divided by J_e is all the data see; "
           "k_s, d_s, b_e scale with it (the filters do not)",
}
MOTOR_SIDE = ("J_a", "b_a", "eta", "k_t")
MOTOR_NOTE = ("not identified by this test (theta is its input): enters only the motor equation, "
              "i.e. the unused r1_MA channel and the simulator; value of the input configuration")


def nozzle_combinations(p):
    """Eq. (4)'s nozzle equation divided by ``J_e``:
    ``beta/theta = (c1 s + c0) / (s^2 + a1 s + a0)``, ``a0 = (k_e + L_a^2 k_s)/J_e``,
    ``a1 = (b_e + L_a^2 d_s)/J_e``, ``c0 = L_a L_g k_s/J_e``, ``c1 = L_a L_g d_s/J_e``."""
    Je, La, Lg = p["J_e"], p["L_a"], p["L_g"]
    return {"a0": (p["k_e"] + La**2 * p["k_s"]) / Je, "a1": (p["b_e"] + La**2 * p["d_s"]) / Je,
            "c0": La * Lg * p["k_s"] / Je, "c1": La * Lg * p["d_s"] / Je}


def physical_from_combinations(c, known):
    """Invert :func:`nozzle_combinations` given ``k_e, L_a, J_e`` (``known``):
    ``k_s = (J_e a0 - k_e)/L_a^2``, ``L_g = c0 L_a/(a0 - k_e/J_e)``,
    ``d_s = J_e c1/(L_a L_g)``, ``b_e = J_e a1 - L_a^2 d_s``."""
    ke, La, Je = known["k_e"], known["L_a"], known["J_e"]
    ks = (Je * c["a0"] - ke) / La**2
    Lg = c["c0"] * La / (c["a0"] - ke / Je)
    ds = Je * c["c1"] / (La * Lg)
    return {"k_s": ks, "L_g": Lg, "d_s": ds, "b_e": Je * c["a1"] - La**2 * ds}


def _foh(num, den, dt):
    """First-order-hold discretisation (the encoder angle is a sampled smooth
    signal: linear between samples, unlike the held current demand)."""
    nd, dd, _ = signal.cont2discrete((num, den), dt, method="foh")
    return nd.ravel(), dd


def _filter_from_rest(b, a, u):
    """``lfilter`` started in steady state at ``u[0]`` (the log starts at rest)."""
    return signal.lfilter(b, a, u, zi=signal.lfilter_zi(b, a) * u[0])[0]


def _impulse_energy(b, a, n):
    """``sum h_k^2`` of the first ``n`` samples of the impulse response of b/a."""
    imp = np.zeros(n)
    imp[0] = 1.0
    h = signal.lfilter(b, a, imp)
    return float(h @ h)


def imu_update_rows(beta, period):
    """Rows where the IMU/EKF stream delivers a new value: every ``period`` rows
    (its rate), at the phase where the reading changes most often; the held
    rows between carry no new information."""
    changed = np.flatnonzero(np.diff(beta) != 0) + 1
    phase = int(np.bincount(changed % period, minlength=period).argmax()) if changed.size else 0
    return np.arange(phase, beta.size, period)


def identify_mechanical(log, axis="pitch", prior=None, source="log", known=None,
                        counts_per_rev=2000, imu_rate_hz=100.0, highpass_hz=2.0,
                        max_deflection_rad=0.1, target_rel=0.05):
    """Identify the nozzle side of Eq. (4) from a mechanical test log.

    Model (output error, linear, input the encoder angle ``theta``, rad):
    ``G(s) = beta/theta = (c1 s + c0)/(s^2 + a1 s + a0)`` (FOH on the log grid);
    potentiometer ``y_a_raw = k_pot G theta + o_pot`` (it reads the nozzle-side
    stroke ``L_a beta``: ``k_pot = (1 + g_pot) L_a``, scale error ``g_pot``);
    IMU ``beta = lag_tau(G theta)(t - D) + o_imu`` (first-order EKF lag
    ``tau``, transport delay ``D``), compared at its update rows only
    (``imu_rate_hz``). Both output errors pass through the same 2nd-order
    Butterworth high-pass (``highpass_hz``, below the test's 5 Hz start): it
    removes the offsets and the slow nozzle loads (gravity mode, operator
    pushes: torques the theta -> beta model does not see) without changing
    the linear relation the model expresses.
    The cost is bias-compensated for the encoder quantisation (input noise,
    uniform, ``q = 2 pi / counts_per_rev``, variance ``q^2/12``, white on a
    moving axis): ``V = sum r^2 - N (q^2/12) ||h||^2`` per output, ``h`` the
    discrete impulse response from theta to that output, so ``E V`` is the
    noise-free-input cost. Weights: per-output residual RMS (two passes).

    ``known`` (default: the prior): ``k_e, L_a, J_e`` to map ``a0, a1, c0, c1``
    to ``k_s, d_s, b_e, L_g`` (:func:`physical_from_combinations`).

    ``target_rel``: the accuracy asked of the physical parameters (the
    bench's 5 %); a physical parameter whose predicted 2-sigma exceeds it is
    reported "not identifiable to the target from this experiment", with its
    cancellation factor (for ``b_e``: ``J_e a1 / b_e``, the amplification of
    a1's relative error) and the record length that would reach it.
    """
    from scipy.optimize import minimize

    where = f"{source} (mechanical test, axis {axis})"
    prior = dict(prior or _default_prior(axis))
    held = {n: float((known or {}).get(n, prior[n])) for n in ("k_e", "L_a", "J_e")}
    t, dt = _time(log, where, 1000, 0.5)
    theta = column(log, f"{axis}.theta", where)
    y_pot = column(log, f"{axis}.y_a_raw", where)
    beta = column(log, f"{axis}.beta", where)
    _need_excitation(theta, f"{axis}.theta", where, 0.05,
                     "the EMA must move: demand above the ~1 A breakaway")
    _need_excitation(y_pot, f"{axis}.y_a_raw", where, 2e-5, "the potentiometer must see the stroke")
    dev = np.max(np.abs(beta - np.median(beta)))
    if dev > max_deflection_rad:
        raise IdentificationError(f"{where}: the nozzle swings {dev:.3f} rad, beyond the "
                                  f"{max_deflection_rad} rad of the linearisation at beta = 0 "
                                  "(gimbal geometry, gravity sin): use a smaller demand")
    upd = imu_update_rows(beta, max(1, int(round(1.0 / (imu_rate_hz * dt)))))
    hp_fast = signal.butter(2, highpass_hz, "highpass", fs=1.0 / dt)
    hp_imu = signal.butter(2, highpass_hz, "highpass", fs=imu_rate_hz)
    q2 = (2 * math.pi / counts_per_rev) ** 2 / 12.0
    c_prior = nozzle_combinations(prior)
    x0 = np.array([c_prior[n] for n in NOZZLE_COMBINATIONS]
                  + [prior["L_a"], 0.01, 0.005])
    names = list(NOZZLE_COMBINATIONS) + ["k_pot", "tau_imu", "D_imu"]
    n_h = int(min(t.size, 4.0 / dt))
    tt = np.arange(t.size) * dt

    def parts(v):
        a0, a1, c0, c1, kp, tau, D = v
        b, a = _foh([c1, c0], [1.0, a1, a0], dt)
        x = _filter_from_rest(b, a, theta)
        al = math.exp(-dt / tau)
        xl = _filter_from_rest(np.array([1 - al]), np.array([1.0, -al]), x)
        xi = np.interp(tt - D, tt, xl)[upd]
        # offsets and slow loads: removed by the high-pass on the output errors
        rp = _filter_from_rest(*hp_fast, kp * x - y_pot)
        rb = _filter_from_rest(*hp_imu, xi - beta[upd])
        e_h = _impulse_energy(b, a, n_h)
        bl, al_ = np.convolve(b, [1 - al]), np.convolve(a, [1.0, -al])
        e_hl = _impulse_energy(bl, al_, n_h)
        return rp, rb, kp * kp * e_h, e_hl

    w = np.array([1.0 / max(np.std(y_pot) * 1e-3, 1e-7), 1.0 / max(np.std(beta) * 1e-3, 1e-6)])

    def cost(z):
        rp, rb, ep, eb = parts(x0 * np.exp(z))
        return (w[0] ** 2 * (rp @ rp - rp.size * q2 * ep)
                + w[1] ** 2 * (rb @ rb - rb.size * q2 * eb)) / (rp.size + rb.size)

    def resid_plain(z):
        rp, rb, _, _ = parts(x0 * np.exp(z))
        return np.r_[w[0] * rp, w[1] * rb]

    nfev = 0
    z = np.zeros(len(names))
    for _ in range(2):
        sol = least_squares(resid_plain, z, method="trf", x_scale=1.0, xtol=1e-10, ftol=1e-10)
        nfev += sol.nfev
        rp, rb, _, _ = parts(x0 * np.exp(sol.x))
        w = np.array([1.0 / max(np.std(rp), 1e-9), 1.0 / max(np.std(rb), 1e-9)])
        z = sol.x
    opt = minimize(cost, z, method="BFGS", options={"gtol": 1e-9, "maxiter": 200})
    nfev += opt.nfev
    z = opt.x
    vals = x0 * np.exp(z)
    # uncertainty: Gauss-Newton at the optimum (weights = 1/residual RMS)
    rp, rb, _, _ = parts(vals)
    w = np.array([1.0 / max(np.std(rp), 1e-12), 1.0 / max(np.std(rb), 1e-12)])
    J = _jacobian(resid_plain, z)
    r0 = resid_plain(z)
    s2 = float(r0 @ r0) / max(1, r0.size - len(names))
    cov = s2 * np.linalg.pinv(J.T @ J)
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    corr = cov / np.outer(np.where(sd > 0, sd, 1), np.where(sd > 0, sd, 1))
    comb = dict(zip(NOZZLE_COMBINATIONS, vals[:4]))
    phys = physical_from_combinations(comb, held)
    # physical 1-sigma by linear propagation of the combinations' covariance
    cov_c = cov[:4, :4] * np.outer(vals[:4], vals[:4])
    keys = ("k_s", "L_g", "d_s", "b_e")
    Jp = np.zeros((4, 4))
    for j, n in enumerate(NOZZLE_COMBINATIONS):
        d = dict(comb)
        d[n] = comb[n] * (1 + 1e-6)
        pj = physical_from_combinations(d, held)
        Jp[:, j] = [(pj[k] - phys[k]) / (comb[n] * 1e-6) for k in keys]
    sd_p = np.sqrt(np.clip(np.diag(Jp @ cov_c @ Jp.T), 0, None))
    short = {}
    for k, n in enumerate(keys):
        rel = sd_p[k] / abs(phys[n]) if phys[n] else math.inf
        if 2 * rel > target_rel:
            # amplification of the combinations' relative errors into this parameter
            kappa = float(np.max(np.abs(Jp[k] * vals[:4] / phys[n]))) if phys[n] else math.inf
            need = (t[-1] - t[0]) * (2 * rel / target_rel) ** 2
            short[n] = (f"NOT identifiable to the {100 * target_rel:.0f} % target from this experiment: "
                        f"predicted 1-sigma {100 * rel:.1f} % (Jacobian, white-residual lower bound), "
                        f"2-sigma {200 * rel:.1f} % > {100 * target_rel:.0f} %; "
                        + (f"b_e = J_e a1 - L_a^2 d_s cancels {100 * (1 - phys[n] / (held['J_e'] * comb['a1'])):.0f} % "
                           f"of J_e a1 (cancellation factor {held['J_e'] * comb['a1'] / phys[n]:.1f}: a1's relative "
                           f"error x{held['J_e'] * comb['a1'] / phys[n]:.1f})" if n == "b_e" else
                           f"largest sensitivity to a relative error of a0, a1, c0, c1: x{kappa:.1f}")
                        + f"; this test would need ~{need:.0f} s of record. The written value is the one "
                        "consistent with the identified combinations (the filters use a1 = (b_e + L_a^2 d_s)/J_e, "
                        "which stays identified), not a measurement of it to the target")
    est = {}
    for n in AXIS_PARAMETERS:
        if n in ("L_m", "R_m", "K_p", "K_i"):
            continue
        if n in keys:
            est[n] = Estimate(n, float(phys[n]), float(sd_p[keys.index(n)]), AXIS_PARAMETERS[n],
                              note=(short[n] + "; " if n in short else "")
                              + f"from a0, a1, c0, c1 given {', '.join(f'{k} = {v:.6g}' for k, v in held.items())}")
        elif n in held:
            est[n] = Estimate(n, held[n], 0.0, AXIS_PARAMETERS[n], True, MECHANICAL_KNOWN[n])
        else:
            est[n] = Estimate(n, float(prior[n]), 0.0, AXIS_PARAMETERS[n], True, MOTOR_NOTE)
    units = {"a0": "1/s^2", "a1": "1/s", "c0": "1/s^2", "c1": "1/s"}
    combos = {n: Estimate(n, float(vals[k]), float(vals[k] * sd[k]), units[n])
              for k, n in enumerate(NOZZLE_COMBINATIONS)}
    x = _filter_from_rest(*_foh([vals[3], vals[2]], [1.0, vals[1], vals[0]], dt), theta)
    o_pot = float(np.mean(y_pot - vals[4] * x))
    al = math.exp(-dt / vals[5])
    xl = np.interp(tt - vals[6], tt, _filter_from_rest(np.array([1 - al]), np.array([1.0, -al]), x))
    o_imu = float(np.mean(beta[upd] - xl[upd]))
    nuis = {"k_pot": Estimate("k_pot", float(vals[4]), float(vals[4] * sd[4]), "m/rad",
                              note=f"potentiometer scale: g_pot = k_pot/L_a - 1 = {vals[4] / held['L_a'] - 1:+.4f}"),
            "tau_imu": Estimate("tau_imu", float(vals[5]), float(vals[5] * sd[5]), "s", note="IMU/EKF lag"),
            "D_imu": Estimate("D_imu", float(vals[6]), float(vals[6] * sd[6]), "s", note="IMU transport delay"),
            "y_a offset": Estimate("y_a offset", o_pot, 0.0, "m", note="with the encoder's zero"),
            "beta offset": Estimate("beta offset", o_imu, 0.0, "rad", note="with the encoder's zero")}
    find = identifiability_findings(names, sd, corr)
    find.extend(f"{n}: {short[n]}" for n in keys if n in short)
    find.insert(0, "identified: beta/theta = (c1 s + c0)/(s^2 + a1 s + a0), the combinations the residual "
                   "filters r2_MA, r1p_MA use; physical k_s, d_s, b_e, L_g follow given k_e, L_a, J_e")
    find.append("not identified (motor side, theta is this fit's input): " + ", ".join(MOTOR_SIDE))
    ypm, ybm = vals[4] * x + o_pot, xl + o_imu
    return Identification("mechanical", axis, source, est, nuis,
                          {"y_a": nrmse(y_pot, ypm), "beta": nrmse(beta[upd], ybm[upd])}, find,
                          (names, corr), t, {"y_a": y_pot, "beta": beta, "theta": theta},
                          {"y_a": ypm, "beta": ybm}, nfev,
                          {"combinations": combos, "known": held, "input": f"{axis}.theta"})


def _jacobian(fun, z, h=1e-6):
    f0 = fun(z)
    J = np.empty((f0.size, z.size))
    for k in range(z.size):
        dz = np.zeros_like(z)
        dz[k] = h
        J[:, k] = (fun(z + dz) - f0) / h
    return J
