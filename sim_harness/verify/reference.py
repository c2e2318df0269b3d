"""Python execution of the generated firmware's discrete design
(:class:`codegen.discrete.design.FirmwareDesign`), written from the design data and
not from the C templates.

* :func:`run_float32` - numpy float32, every multiply and add rounded in the
  order the C performs them (``-ffp-contract=off``), so that its residuals
  and status words are bit-identical to the C;
* :func:`run_float64` - the same design in float64 through
  ``scipy.signal.lfilter`` with the unrounded coefficients: the accuracy
  yardstick for the float32 arithmetic.

Inputs are arrays ``(n_samples, n_raw)`` in ``design.raw_inputs`` order (SI
units); :func:`firmware_inputs` takes them from a simulator log.

Per sample the C does, per axis: validity check and hold
(``valid = lo <= x <= hi``, false for NaN; an invalid reading is replaced
by the last valid one, 0 before any), the derived signals, the residual
sections, then the evaluation of :mod:`codegen.discrete.evaluation`. One DF1 MISO
section computes::

    acc = b0_0 x_0[n]; acc += b1_0 x_0[n-1]; acc += b2_0 x_0[n-2]; (next input) ...
    y[n] = acc + a1 y[n-1];  y[n] += a2 y[n-2]

with the taps beyond the filter's order left out (a section of order m uses
b0..bm and a1..am; the rest are the biquad's zero padding, and adding a zero
product could still turn a -0 into +0).

An adaptive threshold (:class:`codegen.discrete.evaluation.AdaptiveThreshold`)
is, per sample, after the preprocessing and in float32::

    u[n] = b |s[n]|;  u[n] = u[n] + a u[n-1];  t[n] = t0 + u[n]

(``b = g (1 - p)``, ``a = p``, ``u[-1] = 0``), and ``|r| > t[n]`` counts up;
with a rate term the first product is ``b |s[n]| + b_r |s'[n] - s'[n-1]|``
(``b_r = g_r (1 - p) / T``, ``s'[-1] = 0``). A shared one is
``t[n] = t0 + k u_j[n]`` with ``u_j`` the term of the residual it names.

A start-up trim (:func:`trim_residuals`) runs on the residual sections'
outputs, before the evaluation: the window's samples summed one by one in
the residual's type, the offset :func:`~codegen.discrete.evaluation.trim_offset`,
then ``r - offset`` (float32: one rounded subtraction) is both the reported
residual and the evaluated one; the window's samples are inhibited.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from codegen.config.fdi import SharedAdaptive
from codegen.discrete.evaluation import (DETECTED, INHIBITED, ISOLATED, NO_FAULT, fast_level, noise_level,
                                         noise_quiet_level, noise_statistic, pack_status,
                                         quiet_level, trim_offset)
from codegen.apps.fly_safe import LOG_COLUMNS   # noqa: F401  (the simulator column of each raw reading)
from codegen.discrete.signal_chain import power_product



@dataclass
class ReferenceRun:
    """``residuals`` (n, n_residuals), ``status`` (n, n_banks) uint32 or None,
    ``signals`` (n, n_signals), ``thresholds`` (n, n_residuals) or None (the
    C's batch output only): columns in the design's batch layout."""

    residuals: np.ndarray
    status: np.ndarray | None
    signals: np.ndarray
    thresholds: np.ndarray | None = None


def firmware_inputs(design, log):
    """``(n, n_raw)`` float64 raw readings from a :class:`~sim_harness.SimLog`
    (its 1 kHz firmware view) or a firmware-view dict."""
    view = log.firmware_view() if hasattr(log, "firmware_view") else log
    return np.column_stack([np.asarray(view[f"{axis}.{LOG_COLUMNS[name]}"], float)
                            for axis, name in design.raw_inputs])


def _held(x, lo, hi, dtype):
    """Validity flags and the held inputs (last valid value, 0 before any)."""
    x = np.asarray(x, dtype)
    valid = (x >= dtype(lo)) & (x <= dtype(hi))
    n = np.arange(x.shape[0])
    last = np.maximum.accumulate(np.where(valid, n, -1))
    held = np.where(last >= 0, x[np.maximum(last, 0)], dtype(0))
    return valid, held


def _validated(design, inputs, dtype):
    inputs = np.asarray(inputs)
    if inputs.ndim != 2 or inputs.shape[1] != len(design.raw_inputs):
        raise ValueError(f"inputs must be (n, {len(design.raw_inputs)}) in design.raw_inputs order")
    valid = np.empty(inputs.shape, bool)
    held = np.empty(inputs.shape, dtype)
    col = 0
    for ax in design.axes:
        for lo, hi in ax.input_range:
            valid[:, col], held[:, col] = _held(inputs[:, col], lo, hi, dtype)
            col += 1
    return valid, held


def _delayed(x, k):
    out = np.zeros_like(x)
    out[k:] = x[:-k] if k else x
    return out


def _fir_f32(section_b, xs, order):
    """Numerator part of a DF1 MISO section of ``order``, float32, in the C's order."""
    acc = None
    for row, x in zip(section_b, xs):
        for j in range(order + 1):
            term = row[j] * _delayed(x, j)
            acc = term if acc is None else acc + term
    return acc


def _recursion_f32(acc, a, orders):
    """``y[n] = acc[n] + a1 y[n-1]; y[n] += a2 y[n-2]`` for columns of acc
    (float32); column i takes the feedback taps up to ``orders[i]`` only."""
    n, m = acc.shape
    y = np.empty((n, m), np.float32)
    a1 = np.ascontiguousarray(a[:, 0])
    a2 = np.ascontiguousarray(a[:, 1])
    first = np.asarray(orders) >= 1
    second = np.asarray(orders) >= 2
    y1 = np.zeros(m, np.float32)
    y2 = np.zeros(m, np.float32)
    for k in range(n):
        t = np.where(first, acc[k] + a1 * y1, acc[k])
        t = np.where(second, t + a2 * y2, t)
        y[k] = t
        y2 = y1
        y1 = t
    return y


def _run_sections(items, dtype):
    """Evaluate a list of (section, input arrays) in one recursion pass."""
    if not items:
        return []
    if dtype is np.float64:
        out = []
        for sec, xs in items:
            y = 0.0
            for k, x in enumerate(xs):
                b, a = sec.scipy_form(k)
                y = y + lfilter(b, a, x)
            out.append(np.asarray(y, float))
        return out
    accs, coefs = [], []
    for sec, xs in items:
        b32, a32 = sec.float32()
        accs.append(_fir_f32(b32, xs, sec.order))
        coefs.append(a32)
    y = _recursion_f32(np.column_stack(accs), np.array(coefs, np.float32), [sec.order for sec, _ in items])
    return [y[:, i] for i in range(y.shape[1])]


def partner_reading(design, axis, m, sig, scaled):
    """The partner ``o`` of input map ``m`` on ``axis``: from the other axis's
    held readings one sample earlier (0 at the first sample, as after init),
    ``scaled(k, x)`` the k-th partner reading scaled by its gain; one reading
    as it is, three by their median (:func:`median3`). Zeros for a map without
    a cross term or a one-axis design."""
    others = [a.name for a in design.axes if a.name != axis]
    if not m.cross or not others:
        return np.zeros_like(sig[(axis, m.reading)])
    # each reading one sample earlier, then scaled: the gain of the sample's own table (a run-time update)
    vals = [scaled(k, _delayed(sig[(others[0], r)], 1)) for k, (r, _) in enumerate(m.partner)]
    return vals[0] if len(vals) == 1 else median3(*vals)


def median3(a, b, c):
    """``max(min(a, b), min(max(a, b), c))``: the median of three, as the C's ``med3``."""
    return np.maximum(np.minimum(a, b), np.minimum(np.maximum(a, b), c))


def input_map(m, x, o, dtype, coefs=None):
    """:class:`~codegen.discrete.signal_chain.InputMap` ``m`` of reading ``x``
    with partner ``o``, in the C's order (float32: each product and sum rounded);
    ``coefs``: per term a coefficient or a per-sample array (a run-time update)."""
    x, o = np.asarray(x, dtype), np.asarray(o, dtype)
    if coefs is None:
        coefs = m.coefficients32() if dtype is np.float32 else np.array([c for c, _, _ in m.terms], float)
    y = x.copy()
    for c, (_, p, q) in zip(coefs, m.terms):
        y = y + np.asarray(c, dtype) * power_product(x, o, p, q)
    return y


def _signals(design, held, dtype, maps=None):
    """Every chain signal of every axis: {(axis, signal): array}; ``maps``
    {(axis, map signal): (coefficients, partner gains)}, per term / partner
    reading a value or a per-sample array, instead of the design's."""
    sig, col = {}, 0
    for ax in design.axes:
        for name in ax.chain.raw_inputs:
            sig[(ax.name, name)] = held[:, col]
            col += 1
    depth = max(len(ax.chain.levels()) for ax in design.axes)
    for lev in range(depth):
        items, keys = [], []
        for ax in design.axes:
            levels = ax.chain.levels()
            for d in (levels[lev] if lev < len(levels) else ()):
                if d.role == "map":
                    coefs, gains = (maps or {}).get((ax.name, d.name), (None, None))
                    gains = [dtype(g) for _, g in d.section.partner] if gains is None else gains
                    o = partner_reading(design, ax.name, d.section, sig,
                                        lambda k, x, gains=gains: np.asarray(gains[k], dtype) * x)
                    sig[(ax.name, d.name)] = input_map(d.section, sig[(ax.name, d.source)], o, dtype, coefs)
                    continue
                items.append((d.section, [sig[(ax.name, d.source)]]))
                keys.append((ax.name, d.name))
        sig.update(zip(keys, _run_sections(items, dtype)))
    return sig


def _residuals(design, sig, dtype):
    items = []
    for ax in design.axes:
        for b in ax.banks:
            for sec in b.sections:
                items.append((sec, [sig[(ax.name, s)] for s in ax.chain.routes[sec.name]]))
    return np.column_stack(_run_sections(items, dtype))


def _inhibited(invalid, M):
    """Per sample and input: within M samples of init or of an invalid sample."""
    n = np.arange(invalid.shape[0])[:, None]
    event = invalid | (n == 0)
    last = np.maximum.accumulate(np.where(event, n, -1), axis=0)
    return (n - last) < M


def residual_inhibited(design, valid):
    """``(n, n_residuals total)`` bool: residual column (batch order) inhibited by
    an input it depends on (init or an invalid sample within ``inhibit_samples``)."""
    inhibited_in = _inhibited(~valid, design.settings.inhibit_samples)
    cols, col = [], 0
    for ax in design.axes:
        nraw = len(ax.chain.raw_inputs)
        inh_ax = inhibited_in[:, col:col + nraw]
        for b in ax.banks:
            for dep in b.depends:
                cols.append((inh_ax & ((dep >> np.arange(nraw)) & 1).astype(bool)).any(axis=1))
        col += nraw
    return np.column_stack(cols)


def trim_limits(design, dtype):
    """The start-up trim of every residual column (batch order): ``(StartupTrim,
    limit in dtype)`` or None."""
    return [None if lim.trim is None else (lim.trim, dtype(lim.trim.limit))
            for ax in design.axes for b in ax.banks for lim in b.limits]


def trim_residuals(design, residuals, valid, trims, rounding="nearest"):
    """Start-up trim (:mod:`codegen.discrete.evaluation`) of residual columns:
    ``(residuals - offsets, window)``, ``window`` (n, n_residuals) bool the trim
    window's samples (inhibited). ``trims`` per column ``(StartupTrim, limit)``
    or None (:func:`trim_limits`; the q31 model passes integer limits), the sums
    in the residuals' type (float32, float64, or exact integers saturated to
    int32 after the subtraction)."""
    out = np.array(residuals, copy=True)
    window = np.zeros(out.shape, bool)
    if all(t is None for t in trims):
        return out, window
    inh = residual_inhibited(design, valid)
    integer = out.dtype.kind in "iu"
    for c, item in enumerate(trims):
        if item is None:
            continue
        trim, limit = item
        r = out[:, c]
        left, total = trim.samples, (0 if integer else r.dtype.type(0.0))
        for k, blocked in enumerate(inh[:, c].tolist()):
            if blocked:         # an inhibited input restarts the window
                left, total = trim.samples, (0 if integer else r.dtype.type(0.0))
                continue
            total = total + (int(r[k]) if integer else r[k])
            left -= 1
            window[k, c] = True
            if left == 0:
                off = trim_offset(total, trim.samples, limit, rounding)
                if integer:
                    out[k + 1:, c] = np.clip(r[k + 1:].astype(np.int64) - off, -(2**31), 2**31 - 1)
                else:
                    out[k + 1:, c] = r[k + 1:] - off
                break
    return out, window


def _persistence(over, inhibited, N, strong=None, step=1, counts=None):
    """Up/down persistence counter of one residual -> (fired flags, counter > 0);
    a sample ``strong`` (over the fast count's level) steps it up by ``step``;
    ``counts``: an integer array that receives the counter after each sample."""
    fired = np.zeros(over.size, bool)
    counting = np.zeros(over.size, bool)
    up = np.where(strong, step, 1).tolist() if strong is not None else [1] * over.size
    c, f = 0, False
    for k, (o, inh, u) in enumerate(zip(over.tolist(), inhibited.tolist(), up)):
        if inh:
            c, f = 0, False
        elif o:
            c = min(c + u, N)
            f = f or c == N
        else:
            c = max(c - 1, 0)
            f = f and c > 0
        fired[k] = f
        counting[k] = c > 0
        if counts is not None:
            counts[k] = c
    return fired, counting


def _episode(fired_mask):
    """Per sample, the OR of the fired masks since the bank last had nothing fired."""
    out = np.zeros_like(fired_mask)
    seen = 0
    for k, p in enumerate(fired_mask.tolist()):
        seen = (seen | p) if p else 0
        out[k] = seen
    return out


def noise_levels(design):
    """``w^2`` (float32) of every residual column's noise test, None without one."""
    return [noise_level(lim.noise.level) if lim.noise is not None else None
            for ax in design.axes for b in ax.banks for lim in b.limits]


def status_words(design, residuals, valid, thresholds, levels=None, window=None, counters=False):
    """Status words (n, n_banks total) of residual columns against ``thresholds``
    (one per residual column, a scalar or an ``(n,)`` array of adaptive
    thresholds, in the residuals' own type: float32 for the float
    build, integers for the fixed-point one): persistence, inhibition after init
    and invalid inputs, the decision table, the isolation hold and the quiet
    test, packed as the C packs them. ``levels``: per residual column the
    noise test's ``w^2`` in the residuals' type (:func:`noise_levels` for the
    float build, the default), None where it has none; a sample with
    ``v > w^2`` (:func:`~codegen.discrete.evaluation.noise_statistic`) counts
    as over the threshold, and ``v > w^2 / 4`` makes the residual loud.

    Quiet test (``q = quiet_fraction > 0``): residual ``i`` is *loud* when it
    is inhibited, its counter is above 0, not ``|r| < q t`` (:func:`quiet_level`),
    or it fired since the bank last had nothing fired (:func:`_episode`); an
    "isolated" pattern with a loud residual in its doubt mask
    (:meth:`~codegen.discrete.evaluation.DecisionLogic.doubt_mask`) reads
    "detected", and restarts the hold count like a change of pattern.
    ``window``: the start-up trim windows (:func:`trim_residuals`), inhibited too.
    ``counters``: also return the persistence counters after each sample,
    ``(n, n_residuals)`` uint16 (the C's ``count[]``)."""
    q = design.settings.quiet_fraction
    counts = np.zeros(residuals.shape, np.uint16) if counters else None
    levels = noise_levels(design) if levels is None else levels
    inhibited_res = residual_inhibited(design, valid)
    if window is not None:
        inhibited_res = inhibited_res | window
    words, col, rcol = [], 0, 0
    for ax in design.axes:
        nraw = len(ax.chain.raw_inputs)
        inv_ax = ~valid[:, col:col + nraw]
        invalid_mask = (inv_ax * (1 << np.arange(nraw))).sum(axis=1)
        for b in ax.banks:
            fired_mask = np.zeros(residuals.shape[0], np.int64)
            inh_mask = np.zeros(residuals.shape[0], np.int64)
            loud_mask = np.zeros(residuals.shape[0], np.int64)
            for i, lim in enumerate(b.limits):
                r = residuals[:, rcol]
                t = thresholds[rcol]
                inh = inhibited_res[:, rcol]
                strong, step = None, 1
                if lim.fast is not None:
                    ft = fast_level(t, lim.fast.ratio)     # int64 for q31: compared without overflow
                    strong, step = (r > ft) | (r < -ft), lim.fast.step
                over = (r > t) | (r < -t)
                noisy = False
                if lim.noise is not None:
                    v = noise_statistic(r, inh, lim.noise.shift, levels[rcol])
                    over |= v > levels[rcol]
                    noisy = v > noise_quiet_level(levels[rcol])
                fired, counting = _persistence(over, inh, lim.persistence, strong, step,
                                               None if counts is None else counts[:, rcol])
                fired_mask |= fired.astype(np.int64) << i
                inh_mask |= inh.astype(np.int64) << i
                if q:
                    level = quiet_level(t, q)
                    loud = inh | counting | ~((r < level) & (r > -level)) | noisy
                    loud_mask |= loud.astype(np.int64) << i
                rcol += 1
            states, faults, multiple = b.logic.table()
            state, fault = states[fired_mask], faults[fired_mask]
            if q:
                loud_mask |= _episode(fired_mask)
            doubt = np.array([b.logic.doubt_mask(p) for p in range(len(states))], np.int64)[fired_mask] & loud_mask
            hold = design.settings.isolation_hold
            n = np.arange(fired_mask.size)
            if hold:        # samples since the fired pattern last changed or was doubted (from 0 before sample 0)
                change = (fired_mask != np.concatenate([[0], fired_mask[:-1]])) | (doubt != 0)
                settling = (n - np.maximum.accumulate(np.where(change, n, -1))) < hold
            else:
                settling = doubt != 0
            early = (state == ISOLATED) & settling
            state, fault = np.where(early, DETECTED, state), np.where(early, NO_FAULT, fault)
            state = np.where(inh_mask != 0, INHIBITED, state)
            fault = np.where(inh_mask != 0, NO_FAULT, fault)
            multi = np.where(inh_mask != 0, 0, multiple[fired_mask])
            words.append(pack_status(state, fault, fired_mask, invalid_mask, inh_mask, multi))
        col += nraw
    return (np.column_stack(words), counts) if counters else np.column_stack(words)


def threshold_traces(design, signals, dtype=np.float32):
    """The threshold of every residual column (batch order) as the C compares
    it: a scalar for a fixed one, an ``(n,)`` array for an adaptive one (the
    module docstring; float32 bit-exact, or float64 through lfilter), from the
    chain signals ``signals`` ``(n, n_signals total)`` in the batch layout
    (None: every threshold must be fixed)."""
    col = {key: j for j, key in enumerate(design.signals)}
    out, items, shared = [], [], []
    for ax in design.axes:
        for b in ax.banks:
            first = len(out)
            for lim in b.limits:
                out.append(dtype(lim.threshold))
                if lim.adaptive is None:
                    continue
                if signals is None:
                    raise ValueError(f"{ax.name}.{b.name}: an adaptive threshold needs the chain signals")
                if isinstance(lim.adaptive, SharedAdaptive):
                    shared.append((len(out) - 1, first + b.names.index(lim.adaptive.share), lim.adaptive.scale))
                else:
                    items.append((len(out) - 1, _adaptive_input(design, lim.adaptive, ax.name, signals, col, dtype),
                                  lim.adaptive.pole(design.sample_time)))
    if not items:
        return out
    if dtype is np.float64:
        u = {i: lfilter([1.0], [1.0, -ga], x) for i, x, ga in items}
    else:
        acc = np.column_stack([x for _, x, _ in items])
        a = np.array([[ga, 0.0] for *_, ga in items], np.float32)
        u = dict(zip((i for i, *_ in items), _recursion_f32(acc, a, [1] * len(items)).T))
    for i, m in u.items():
        out[i] = out[i] + m
    for i, j, k in shared:   # t_i = t_i + k u_j, one product and one sum
        out[i] = out[i] + dtype(k) * u[j]
    return out


def first_difference(x):
    """``x[n] - x[n-1]`` with ``x[-1] = 0``, in ``x``'s dtype (the C's ``s - s_z1``
    after init: the delay line starts at 0)."""
    return x - np.concatenate([np.zeros(1, x.dtype), x[:-1]])


def _adaptive_input(design, ad, axis, signals, col, dtype):
    """``b |s_n| (+ b_r |s'_n - s'_{n-1}|)``, the input of an adaptive
    threshold's recursion, in ``dtype`` and the C's operation order
    (``s'_{-1} = 0``)."""
    gb, _ = ad.coefficients(design.sample_time)
    x = dtype(gb) * np.abs(np.asarray(signals[:, col[(axis, ad.signal)]], dtype))
    if ad.rate_signal is not None:
        s = np.asarray(signals[:, col[(axis, ad.rate_signal)]], dtype)
        step = np.abs(first_difference(s))
        x = x + dtype(ad.rate_coefficient(design.sample_time)) * step
    return x


def _status(design, residuals, valid, signals=None, window=None, counters=False):
    return status_words(design, residuals, valid, threshold_traces(design, signals), window=window,
                        counters=counters)


def run_float32(design, inputs, status=True):
    """Bit-exact float32 execution (see the module docstring)."""
    valid, held = _validated(design, np.asarray(inputs, np.float32), np.float32)
    sig = _signals(design, held, np.float32)
    res, window = trim_residuals(design, _residuals(design, sig, np.float32), valid, trim_limits(design, np.float32))
    signals = np.column_stack([sig[k] for k in design.signals])
    return ReferenceRun(res, _status(design, res, valid, signals, window) if status else None, signals)


def _switched_maps(design, n, schedule):
    """The ``maps`` of :func:`_signals` for a schedule: an input map's terms follow
    its own axis's table (extras ``map:<reading>:<j>``), its partner gains the
    other axis's (``partner:<reading>:<k>``: gains of that axis's readings)."""
    maps = {}
    for ai, ax in enumerate(design.axes):
        for d in ax.chain.derived:
            if d.role != "map":
                continue
            coefs = [np.full(n, c, np.float32) for c in d.section.coefficients32()]
            gains = [np.full(n, np.float32(g), np.float32) for _, g in d.section.partner]
            for k, a, extras in sorted(((e[0], e[1], e[4]) for e in schedule if len(e) > 4), key=lambda e: e[0]):
                for name, v in extras.items():
                    kind, reading, j = name.split(":")
                    if reading != d.source:
                        continue
                    if kind == "map" and a == ai:
                        coefs[int(j)][k:] = np.float32(v)
                    elif kind == "partner" and a != ai:
                        gains[int(j)][k:] = np.float32(v)
            maps[(ax.name, d.name)] = (coefs, gains)
    return maps


def run_float32_switched(design, inputs, schedule, counters=False):
    """:func:`run_float32` whose coefficients of an axis switch from a sample on:
    ``schedule`` = [(sample, axis index, term_b, res_a[, extras])], the update's
    float32 table (term rows, section rows; ``extras`` {name: value} its
    input-map terms and partner gains, :func:`codegen.discrete.coefficients.execute_extras`)
    in force from that sample's step (the C's begin_step) on. Same operations
    as the C (the start-up trims after the sections). Returns (residuals,
    status) and, with ``counters``, the persistence counters."""
    x = np.asarray(inputs, np.float32)
    n = x.shape[0]
    valid, held = _validated(design, x, np.float32)
    sig = _signals(design, held, np.float32, _switched_maps(design, n, schedule))
    cols = []
    for ai, ax in enumerate(design.axes):
        secs = [s for b in ax.banks for s in b.sections]
        tables = [(0, np.concatenate([s.float32()[0] for s in secs]), np.array([s.float32()[1] for s in secs]))]
        tables += sorted(((e[0], e[2], e[3]) for e in schedule if e[1] == ai), key=lambda t: t[0])
        t0 = 0
        for i, s in enumerate(secs):
            xs = [sig[(ax.name, r)] for r in ax.chain.routes[s.name]]
            nt = len(xs)
            acc = np.empty(n, np.float32)
            a_of = np.empty((n, 2), np.float32)
            for j, (k, tb, ta) in enumerate(tables):
                end = tables[j + 1][0] if j + 1 < len(tables) else n
                acc[k:end] = _fir_f32(np.asarray(tb, np.float32)[t0:t0 + nt], xs, s.order)[k:end]
                a_of[k:end] = np.asarray(ta, np.float32)[i]
            t0 += nt
            y = np.empty(n, np.float32)
            y1 = y2 = np.float32(0)
            for m in range(n):  # feedback taps up to the section's order, as the C
                r = acc[m] + a_of[m, 0] * y1 if s.order >= 1 else acc[m]
                r = r + a_of[m, 1] * y2 if s.order >= 2 else r
                y[m], y2, y1 = r, y1, r
            cols.append(y)
    res, window = trim_residuals(design, np.column_stack(cols), valid, trim_limits(design, np.float32))
    out = _status(design, res, valid, np.column_stack([sig[k] for k in design.signals]), window, counters)
    return (res, *out) if counters else (res, out)


def run_float64(design, inputs):
    """float64 execution through scipy.signal.lfilter (residuals, start-up trim
    in float64, and signals; no status) of the inputs rounded to float32, as the
    C receives them."""
    inputs = np.asarray(inputs, np.float32).astype(np.float64)
    valid, held = _validated(design, inputs, np.float64)
    sig = _signals(design, held, np.float64)
    res, _ = trim_residuals(design, _residuals(design, sig, np.float64), valid, trim_limits(design, np.float64))
    return ReferenceRun(res, None, np.column_stack([sig[k] for k in design.signals]))
