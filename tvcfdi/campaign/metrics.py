"""Detection metrics of one run, from the firmware's own outputs.

Inputs are what the generated C returns per sample ``k`` (period ``dt``):
residuals ``r`` and one status word per bank (:mod:`codegen.discrete.evaluation`),
and the faults that were injected. A bank *alarms* at ``k`` when its state
is detected, isolated or not isolable; "inhibited" is not an alarm.

Per injected fault ``f`` (onset sample ``k0``, active samples ``A_f``, bank
``b`` of the decision-table row that names it, window ``W = detect_window_s``):

* detected: bank ``b`` alarms at some ``k`` in ``[k0, k0 + W/dt]`` (if it was
  already alarming before ``k0``, its fired pattern must change); delay ``(k - k0) dt``;
* isolated: bank ``b`` is "isolated" naming ``f`` in that window;
* wrong isolation: at some ``k`` in ``A_f`` a bank of ``f``'s axis is
  "isolated", without the MULTIPLE flag, naming a row no active fault maps to;
* coverage: the fraction of ``A_f`` in which bank ``b`` alarms;
* peak ratio: ``max |r_i| / t_i`` over ``A_f`` and the residuals of ``b``.

Per residual, on fault-free time: the peak and critical ratios (below), and
``noise_rms``, the largest ``sqrt(v)`` of the noise test's statistic
(:func:`rms_change`: its window, or :data:`NOISE_WINDOW` for a residual without
one); ``noise_ratio`` = ``noise_rms / w`` for a residual with a noise test:
below 1, the test never counts a fault-free sample.

The warm-up is the inhibit window plus the longest start-up trim window
(:attr:`codegen.config.fdi.FDISettings.settle_samples`); a trim window that
an invalid input pushes later is inhibited in the status words, so the bank
reads "inhibited" there and the critical levels reset the counter over it
like over every inhibited sample.

Fault-free time of an axis: the samples after the warm-up with no fault of
that axis active and none stopped within ``recovery_s``. A false alarm is
an episode (a maximal run of samples) of fault-free time in which a bank
alarms. ``critical levels``: per residual and candidate persistence ``N``,
the smallest threshold at which the firmware's up/down counter (see
:mod:`codegen.discrete.evaluation`) never fires on the fault-free samples (the
counter reset outside them): a threshold must exceed it.

With adaptive thresholds (``thresholds``: the trace ``t_i[k]`` the firmware
compared with) every ratio is of ``|r_i[k]| / t_i[k]``, and a critical level is
``lambda t_i`` (``t_i`` the configured floor): the whole trace, floor and
gain, scaled by ``lambda`` just does not fire. For a fixed threshold both
readings are the ones above.

Thresholds scaled after the fact (the ROC of :mod:`tvcfdi.campaign.roc`),
for every ``lambda`` of :data:`ROC_SCALES`: every threshold is ``lambda``
times the firmware's (the trace as a whole, floor and adaptive terms, as
``tvcfdi thresholds`` scales them); noise tests keep their levels (designed
on their own, ``noise_margin``). Residual ``i`` is over at ``k`` when
``a_i[k] > lambda``, ``a_i = |r_i| / t_i``, or ``+inf`` where its noise test
counts the sample (``sqrt(v_i) > w_i``, :func:`rms_change`: over at every
scale), and takes a fast count's step when ``|r_i| / t_i > ratio lambda``.
Stored per run (:mod:`tvcfdi.campaign.counters`):

* per bank, ``roc_false_alarms``: the fault-free stretches (counters reset
  outside fault-free time and while the bank is inhibited, as for the
  critical levels) in which it alarms, separated by ``max N`` samples with
  every residual under ``lambda``; at ``lambda = 1`` this is the false-alarm
  episode count unless the bank clears and alarms again within ``N`` samples;
* per fault, ``roc_detect_ms``: the detection delay at each ``lambda`` (None:
  not within the window), the counters of its bank starting from 0 at the
  onset and held at 0 while the bank is inhibited, and ``detect_scale``, the
  largest ``lambda`` at which it is still detected within the window. Only
  detection is rescaled: isolation needs the whole decision logic (hold,
  quiet test) on every residual's trajectory, and is measured at ``lambda = 1``.

Per fault with a bank, ``regions``: the detectability map's counts
(:mod:`tvcfdi.campaign.detectability`) over its active samples from
``detect_window_s`` after the onset: per bin of the faulted axis's operating
point (true ``|beta|`` in deg, ``|d beta / dt|`` in deg/s, motor current
``|i|`` in A; the last bin of each open above), the samples, those in which
its bank alarms and those in which it isolates this fault.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from codegen.discrete.evaluation import (DETECTED, INHIBITED, ISOLATED, NO_FAULT, NOISE_CLIP, NOT_ISOLABLE, STATE_NAMES,
                                         status_field)
from sim_harness.sim.faults import SIGNALS, UNITS
from tvcfdi.campaign.counters import alarm_segments, critical_level, first_fire
from tvcfdi.campaign.detectability import region_counts

#: threshold scales of the stored ROC (every level of a bank times lambda); the
#: lowest also bounds the stretches of :func:`~tvcfdi.campaign.counters.alarm_segments`
ROC_SCALES = (0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.5, 1.75, 2.0, 2.5, 3.0)
#: the SI unit of each signal family (a fault's ``unit_si``)
SI_UNITS = {"current": "A", "angle": "rad", "rate": "rad/s", "length": "m"}

#: simulator fault signals that no sensor row names: the faults they stand for
#: (a fault of the current-demand reading enters Eq. 3 where f1_PS does)
FAULT_ALIASES = {"power_unit": "f1_PS", "i_ref": "f1_PS"}


@dataclass(frozen=True)
class BankView:
    """One bank of the generated firmware: where its outputs are and what they mean."""

    axis: str
    name: str
    status_col: int
    residual_cols: tuple
    residuals: tuple          # names
    thresholds: tuple         # residual units
    persistence: tuple        # samples
    faults: tuple             # decision-table row names, index = status fault field
    fast: tuple = ()          # per residual: its FastCount, or None (empty: none has one)
    noise: tuple = ()         # per residual: its NoiseTest, or None (empty: none has one)


def bank_views(design):
    """The :class:`BankView` of every bank of a :class:`codegen.discrete.design.FirmwareDesign`."""
    out, rcol, scol = [], 0, 0
    for ax in design.axes:
        for b in ax.banks:
            n = len(b.sections)
            out.append(BankView(ax.name, b.name, scol, tuple(range(rcol, rcol + n)),
                                tuple(s.name for s in b.sections), tuple(l.threshold for l in b.limits),
                                tuple(l.persistence for l in b.limits), tuple(b.logic.faults),
                                tuple(l.fast for l in b.limits), tuple(l.noise for l in b.limits)))
            rcol += n
            scol += 1
    return out


def _row_key(name):
    """"i_meas_1 (f2_PS)" -> {"i_meas_1", "f2_PS"}: the names a decision-table row answers to."""
    head, _, rest = name.partition(" (")
    return {head.strip(), rest.rstrip(")").strip()} - {""}


def fault_target(banks, axis, signal):
    """``(bank index, row index)`` of the decision-table row for a fault of
    ``signal`` on ``axis``, or None when no bank has one (the FDI cannot name it)."""
    wanted = FAULT_ALIASES.get(signal, signal)
    for bi, b in enumerate(banks):
        if b.axis != axis:
            continue
        for fi, row in enumerate(b.faults):
            if wanted in _row_key(row):
                return bi, fi
    return None


#: window (samples) of the noise statistic reported for a residual without a noise test
NOISE_WINDOW = 1024


def rms_change(r, reset, window, level=None):
    """``sqrt(v_n)`` of the noise test (:mod:`codegen.discrete.evaluation`) in
    float64: the exponentially weighted mean square of ``r_n - r_{n-1}`` over
    ``window`` samples (each squared change clipped at ``NOISE_CLIP level^2``
    when the test's ``level`` is given), restarted from 0 after every ``reset``
    stretch."""
    r = np.asarray(r, float)
    d2 = np.diff(r, prepend=0.0) ** 2
    if level is not None:
        d2 = np.minimum(d2, NOISE_CLIP * level * level)
    v = np.zeros(r.size)
    p = 1.0 - 1.0 / window
    for k0, k1 in _episodes(~np.asarray(reset, bool)):
        v[k0:k1] = lfilter([1.0 / window], [1.0, -p], d2[k0:k1])
    return np.sqrt(v)


def _episodes(mask):
    """``[(start, stop)]`` of the runs of True in ``mask`` (stop exclusive)."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def fault_size(f):
    """``(magnitude, unit, magnitude_si, unit_si)`` of a fault's size field, in
    the unit its file wrote and in SI: a bias's or an intermittent fault's
    magnitude, a drift's rate (unit/s), a noise's sigma, a scale fault's
    factor (no unit), a stuck fault's value (None when it holds the last
    reading)."""
    family = SIGNALS[f.signal][0]
    unit = f.unit or SI_UNITS[family]
    key = {"bias": "magnitude", "intermittent": "magnitude", "drift": "rate", "noise": "sigma",
           "scale": "factor", "stuck": "value"}[f.type]
    si = getattr(f, key)
    if si is None:
        return None, unit, None, SI_UNITS[family]
    if f.type == "scale":
        return float(si), "", float(si), ""
    written = float(f"{si / UNITS[family][unit]:.12g}")    # undo the scaling's last-bit rounding
    suffix = "/s" if f.type == "drift" else ""
    return written, unit + suffix, float(si), SI_UNITS[family] + suffix


def _verdict(bank, state, fault, multiple):
    name = STATE_NAMES[int(state)]
    if state == ISOLATED:
        name += f": {bank.faults[int(fault)]}" + (" (or several)" if multiple else "")
    return name


def normalised(banks, residuals, thresholds=None):
    """``|r| / t`` (n, n_res) float64: ``thresholds`` one per residual column, a
    scalar or an ``(n,)`` adaptive trace (default: each bank's fixed ones)."""
    a = np.abs(np.asarray(residuals, float))
    out = np.zeros_like(a)
    for b in banks:
        for c, th in zip(b.residual_cols, b.thresholds):
            out[:, c] = a[:, c] / np.asarray(th if thresholds is None else thresholds[c], float)
    return out


def evaluate_run(banks, residuals, status, faults, dt, warmup, detect_window_s=1.0, recovery_s=1.0,
                 candidates=None, thresholds=None, operating=None, edges=None):
    """The metrics of one run (see the module docstring) as a JSON-able dict.

    ``residuals`` (n, n_res) in residual units, ``status`` (n, n_banks) uint32,
    ``faults`` the injected :class:`sim_harness.sim.faults.Fault` list (SI),
    ``warmup`` samples excluded at the start, ``candidates`` residual name ->
    persistences for which to report critical levels (default: the configured one),
    ``thresholds`` the per-column thresholds the firmware used (:func:`normalised`),
    ``operating`` ``{axis: (n, 3)}`` the operating point (``|beta|`` deg,
    ``|d beta/dt|`` deg/s, ``|i|`` A) and ``edges`` the
    :class:`~tvcfdi.campaign.detectability.Edges` of the map (no map without them).
    """
    ratio = normalised(banks, residuals, thresholds)
    n = status.shape[0]
    t = np.arange(n) * dt
    status = np.asarray(status, np.uint32)
    state = status_field(status, "state").astype(np.int64)
    fidx = status_field(status, "fault").astype(np.int64)
    multi = status_field(status, "multiple").astype(bool)
    fired = status_field(status, "fired").astype(np.int64)
    alarm = (state == DETECTED) | (state == ISOLATED) | (state == NOT_ISOLABLE)
    after_warmup = np.arange(n) >= warmup
    W = int(round(detect_window_s / dt))
    R = int(round(recovery_s / dt))

    actives = [f.active(t, dt) for f in faults]
    targets = [fault_target(banks, f.axis, f.signal) for f in faults]
    axes = sorted({b.axis for b in banks})
    busy = {a: np.zeros(n, bool) for a in axes}
    for f, on in zip(faults, actives):
        if f.axis in busy and on.any():
            last = int(np.flatnonzero(on)[-1])
            busy[f.axis] |= on
            busy[f.axis][last + 1:last + 1 + R] = True
    free = {a: after_warmup & ~busy[a] for a in axes}
    # rows named by an active fault, per bank and sample
    named = [np.zeros(n, np.int64) for _ in banks]
    for on, tg in zip(actives, targets):
        if tg is not None:
            named[tg[0]] |= on.astype(np.int64) << tg[1]

    # per residual column: the noise statistic's rms and the ratio a_i of the rescaled evaluation
    rms, over = {}, ratio.copy()
    for b in banks:
        inh = state[:, b.status_col] == INHIBITED
        for c, noise in zip(b.residual_cols, b.noise or (None,) * len(b.residuals)):
            rms[c] = rms_change(residuals[:, c], inh, noise.window if noise else NOISE_WINDOW,
                                noise.level if noise else None)
            if noise is not None:       # a sample its noise test counts is over at every scale
                over[rms[c] > noise.level, c] = np.inf
    scales = np.array(ROC_SCALES)

    false_alarms = []
    for bi, b in enumerate(banks):
        col = b.status_col
        for k0, k1 in _episodes(alarm[:, col] & free[b.axis]):
            mask = int(np.bitwise_or.reduce(fired[k0:k1, col]))
            false_alarms.append({
                "axis": b.axis, "bank": b.name, "start_s": float(t[k0]), "end_s": float(t[k1 - 1] + dt),
                "residuals": [r for i, r in enumerate(b.residuals) if mask >> i & 1],
                "verdict": _verdict(b, state[k0, col], fidx[k0, col], multi[k0, col])})

    out_faults = []
    for f, on, tg in zip(faults, actives, targets):
        rec = {"label": f.label or f.signal, "axis": f.axis, "signal": f.signal, "type": f.type,
               "start_s": f.start_s, "stop_s": f.stop_s if math.isfinite(f.stop_s) else None,
               "bank": None, "detect_ms": None, "isolate_ms": None, "first_verdict": "missed",
               "wrong_isolation": False, "wrong_names": [], "coverage": 0.0, "peak_ratio": 0.0,
               "detect_scale": None, "roc_detect_ms": None, "regions": []}
        rec["magnitude"], rec["unit"], rec["magnitude_si"], rec["unit_si"] = fault_size(f)
        idx = np.flatnonzero(on)
        if idx.size == 0:
            out_faults.append(rec)
            continue
        k0 = int(idx[0])
        win = slice(k0, min(n, k0 + W + 1))
        if tg is not None:
            b = banks[tg[0]]
            col = b.status_col
            rec["bank"] = b.name
            react = alarm[win, col]
            if k0 > 0 and alarm[k0 - 1, col]:   # already alarming (an earlier fault): its fired pattern must change
                react = react & (fired[win, col] != fired[k0 - 1, col])
            hit = np.flatnonzero(react)
            if hit.size:
                k = k0 + int(hit[0])
                rec["detect_ms"] = 1000.0 * (k - k0) * dt
                rec["first_verdict"] = _verdict(b, state[k, col], fidx[k, col], multi[k, col])
            iso = np.flatnonzero((state[win, col] == ISOLATED) & (fidx[win, col] == tg[1]))
            if iso.size:
                rec["isolate_ms"] = 1000.0 * int(iso[0]) * dt
            rec["coverage"] = float(alarm[idx, col].mean())
            rec["peak_ratio"] = float(ratio[np.ix_(idx, list(b.residual_cols))].max())
            cols = list(b.residual_cols)
            held = state[win, col] == INHIBITED
            fast = b.fast or (None,) * len(cols)
            k = first_fire(over[win][:, cols], ratio[win][:, cols], held, b.persistence, fast, scales)
            rec["roc_detect_ms"] = [None if x < 0 else 1000.0 * int(x) * dt for x in k]
            rec["detect_scale"] = max(critical_level(over[win, c], held, N, fs, ratio[win, c])
                                      for c, N, fs in zip(cols, b.persistence, fast))
            if operating is not None and edges is not None and f.axis in operating:
                steady = idx[idx >= k0 + W]
                rec["regions"] = region_counts(edges, operating[f.axis][steady], alarm[steady, col],
                                               (state[steady, col] == ISOLATED) & (fidx[steady, col] == tg[1]), dt)
        wrong = set()
        for bi, b in enumerate(banks):
            if b.axis != f.axis:
                continue
            col = b.status_col
            bad = (on & (state[:, col] == ISOLATED) & ~multi[:, col] & (fidx[:, col] != NO_FAULT)
                   & ((named[bi] >> np.minimum(fidx[:, col], 62)) & 1 == 0))
            wrong |= {f"{b.name}: {b.faults[int(i)]}" for i in np.unique(fidx[bad, col])}
        rec["wrong_isolation"] = bool(wrong)
        rec["wrong_names"] = sorted(wrong)
        out_faults.append(rec)

    levels, peaks, roc_false_alarms = [], [], []
    for b in banks:
        reset = ~free[b.axis] | (state[:, b.status_col] == INHIBITED)
        none = (None,) * len(b.residuals)
        cols = list(b.residual_cols)
        roc_false_alarms.append({"axis": b.axis, "bank": b.name, "episodes": alarm_segments(
            over[:, cols], ratio[:, cols], reset, b.persistence, b.fast or none, scales).tolist()})
        for c, name, th, N, fast, noise in zip(b.residual_cols, b.residuals, b.thresholds, b.persistence,
                                               b.fast or none, b.noise or none):
            fixed = thresholds is None or np.ndim(thresholds[c]) == 0
            # levels in residual units: of |r| (fixed threshold), or lambda t_i (adaptive)
            a, unit = (np.abs(np.asarray(residuals[:, c], float)), 1.0) if fixed else (ratio[:, c], th)
            ok = ~reset
            level = {m: critical_level(a, reset, m, fast) * unit for m in {N, *(candidates or {}).get(name, ())}}
            noise_rms = float(rms[c][ok].max()) if ok.any() else 0.0
            peaks.append({"axis": b.axis, "residual": name,
                          "peak_ratio": float(ratio[ok, c].max()) if ok.any() else 0.0,
                          "critical_ratio": level[N] / th, "noise_rms": noise_rms,
                          "noise_ratio": noise_rms / noise.level if noise else None})
            levels += [{"axis": b.axis, "residual": name, "persistence": int(m), "level": level[m]}
                       for m in sorted((candidates or {}).get(name, ()))]

    inhibited = sum(float(((state[:, b.status_col] == INHIBITED) & after_warmup).sum()) for b in banks)
    return {"fault_free_s": float(sum(free[a].sum() for a in axes) * dt),
            "inhibited_s": inhibited * dt, "false_alarms": false_alarms, "faults": out_faults,
            "peaks": peaks, "levels": levels, "roc_false_alarms": roc_false_alarms}
