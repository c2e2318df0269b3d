"""The firmware's up/down persistence counter in closed form, over whole
runs at once (numpy, no loop over samples).

The counter of a residual (:mod:`codegen.discrete.evaluation`): per sample
a step ``x[k] = +1`` when the residual is over its threshold ``t`` (a fast
count's ``step`` when it is over ``ratio t``), ``-1`` otherwise;
``c[k] = clip(c[k-1] + x[k], 0, N)``, held at 0 where ``reset``; the
residual fires when ``c`` reaches ``N`` and clears when it is back at 0.
Until its first firing after a reset ``c[k] = max(0, S[k] - min_{j<k} S[j])``
(``S`` the running sum of the steps, ``S[-1] = 0``: Kadane's maximum
subarray), so it fires in a stretch iff some sub-stretch's steps sum to
``N``. Everything here is stated for a threshold scaled by ``lambda``: a
sample is over when its ratio ``a = |r| / t`` is over ``lambda`` (and
takes the fast step when ``strong = |r| / t`` is over ``ratio lambda``).

Two facts make it cheap:

* a sample at or under the lowest ``lambda`` asked about steps -1 at every
  ``lambda``, and a run of such samples acts as one step of minus its
  length (it never ends or starts a best sub-stretch inside it): runs are
  merged (:func:`_elements`), what remains is the rare samples near or over
  the threshold;
* ``N`` consecutive samples under ``lambda`` bring every counter of
  persistence ``<= N`` back to 0: the stretches between them are
  independent (:func:`alarm_segments`).

:func:`critical_level` is the smallest ``lambda`` at which the counter never
fires (a threshold design's level), :func:`first_fire` the sample at which
it first fires for each ``lambda`` of a grid (a fault's detection delay),
:func:`alarm_segments` the number of independent stretches in which a bank
alarms for each ``lambda`` (its false-alarm episodes).
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import minimum_filter1d


def _window_floor(a, reset, n):
    """The largest ``min(a[j:j+n])`` over windows of ``n`` samples without a
    reset: the counter fires at every threshold under it (``-inf`` if no window)."""
    if n > a.size:
        return -np.inf
    b = np.where(reset, -np.inf, a)
    return float(minimum_filter1d(b, size=n, mode="constant", cval=-np.inf).max())


def _elements(keep, reset):
    """Samples kept one by one, the runs between them merged: ``(first sample
    of each element, kept flag, quiet samples merged, reset inside)``."""
    n = keep.size
    start = keep.copy()
    start[0] = True
    start[1:] |= keep[:-1]            # the sample after a kept one starts a merged run
    first = np.flatnonzero(start)
    elem = np.cumsum(start) - 1
    quiet = np.bincount(elem, weights=(~keep & ~reset), minlength=first.size).astype(np.int64)
    resets = np.bincount(elem, weights=reset & ~keep, minlength=first.size) > 0
    del n
    return first, keep[first], quiet, resets


def _steps(kept, quiet, resets, a, strong, lam, fast):
    """The counter steps ``(G, E)`` of the elements at thresholds ``lam`` (G,):
    +1 (a fast count's step) / -1 for a kept sample, minus its length for a
    merged run, a large negative number for one holding a reset."""
    over = a[None, :] > lam[:, None]
    x = np.where(over, 1, -1).astype(np.int64)
    up = 1
    if fast is not None:
        up = int(fast.step)
        x = np.where(strong[None, :] > fast.ratio * lam[:, None], up, x)
    big = np.int64(up * (int(quiet.sum()) + kept.size + 1))
    x = np.where(kept[None, :], x, -quiet[None, :])
    return np.where(resets[None, :], -big, x), big


def _best_ending(x):
    """``S[k] - min_{j<k} S[j]`` along the last axis: the best sum of a stretch ending at ``k``."""
    s = np.cumsum(x, axis=-1)
    low = np.minimum.accumulate(np.concatenate([np.zeros(s.shape[:-1] + (1,), s.dtype), s[..., :-1]], axis=-1),
                                axis=-1)
    return s - np.minimum(low, 0)


def critical_level(a, reset, n, fast=None, strong=None):
    """Smallest ``t`` such that the counter with persistence ``n`` on
    ``a > t`` never fires; ``reset`` marks samples where it is held at 0.
    With a ``fast`` count (:class:`~codegen.config.fdi.FastCount`) a sample
    steps by ``step`` when ``strong > ratio t`` (``strong`` defaults to
    ``a``; it must not exceed ``a``). The answer is one of the values
    (or 0): the smallest at which no sub-stretch's steps sum to ``n``."""
    a = np.asarray(a, float)
    reset = np.asarray(reset, bool)
    strong = a if strong is None else np.asarray(strong, float)
    ok = ~reset
    if not ok.any():
        return 0.0
    floor = _window_floor(a, reset, n)      # it fires below: only values above matter one by one
    keep = ok & (a > floor) if floor > 0 else ok
    vals = a[keep]
    if fast is not None:        # the steps also change where t crosses strong / ratio
        vals = np.concatenate([vals, strong[keep] / fast.ratio])
    vals = np.unique(np.concatenate([vals, [floor]]) if floor > 0 else vals)
    vals = vals[vals >= floor] if floor > 0 else vals
    if vals.size == 0:
        return 0.0
    first, kept, quiet, resets = _elements(keep, reset)
    av, sv = a[first], strong[first]

    def fires(t):
        x, _ = _steps(kept, quiet, resets, av, sv, np.array([t]), fast)
        return bool(_best_ending(x[0]).max() >= n)

    if fires(vals[-1]):          # cannot happen (nothing exceeds the maximum); kept for safety
        return float(vals[-1])
    if floor <= 0 and not fires(0.0 if vals[0] > 0 else -1.0):
        return 0.0
    lo, hi = -1, vals.size - 1   # fires(vals[lo]) (or below all), not fires(vals[hi])
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if fires(vals[mid]):
            lo = mid
        else:
            hi = mid
    return float(vals[hi])


def first_fire(a, strong, reset, persistence, fast, scales):
    """Per scale of ``scales`` (G,), the first sample at which any of the
    residuals (columns of ``a`` / ``strong`` (n, m), counters from 0 at sample
    0, ``persistence`` and ``fast`` per column) fires, or -1: ``(G,)`` int."""
    a = np.asarray(a, float)
    lam = np.asarray(scales, float)
    out = np.full(lam.size, a.shape[0], np.int64)
    for i, (N, f) in enumerate(zip(persistence, fast)):
        kept = np.ones(a.shape[0], bool)
        x, _ = _steps(kept, np.zeros(a.shape[0], np.int64), np.asarray(reset, bool), a[:, i],
                      np.asarray(strong, float)[:, i], lam, f)
        hit = _best_ending(x) >= N
        k = np.where(hit.any(axis=1), hit.argmax(axis=1), a.shape[0])
        out = np.minimum(out, k)
    return np.where(out < a.shape[0], out, -1)


def alarm_segments(a, strong, reset, persistence, fast, scales):
    """Per scale of ``scales`` (G,, ascending), the number of stretches in
    which a bank alarms: ``a`` / ``strong`` (n, m) the ratios of its
    residuals, ``reset`` (n,) where every counter is held at 0. Stretches
    are separated by resets and by ``max(persistence)`` consecutive samples
    with every residual at or under the scale (each counter is 0 after them);
    a stretch counts once however often the bank clears and alarms again
    inside it. ``(G,)`` int."""
    a = np.asarray(a, float)
    strong = np.asarray(strong, float)
    reset = np.asarray(reset, bool)
    lam = np.asarray(scales, float)
    if a.size == 0:
        return np.zeros(lam.size, np.int64)
    keep = ~reset & (a.max(axis=1) > lam[0])
    if not keep.any():
        return np.zeros(lam.size, np.int64)
    first, kept, quiet, resets = _elements(keep, reset)
    av, sv = a[first], strong[first]
    # quiet elements at each scale: a kept sample with every residual under it, a merged run without reset
    calm = np.where(kept[None, :], ~(av.max(axis=1)[None, :] > lam[:, None]), ~resets[None, :])
    weight = np.where(kept, 1, quiet)[None, :] * calm
    idx = np.arange(first.size)
    last_loud = np.maximum.accumulate(np.where(calm, -1, idx[None, :]), axis=1)
    total = np.cumsum(weight, axis=1)
    base = np.where(last_loud >= 0, np.take_along_axis(total, np.maximum(last_loud, 0), axis=1), 0)
    run = total - base                   # calm samples since the last loud element, inclusive
    N = int(max(persistence))
    boundary = (calm & (run >= N) & (run - weight < N)) | resets[None, :]
    alarm = np.zeros(boundary.shape, bool)
    for i, (n_i, f) in enumerate(zip(persistence, fast)):
        x, big = _steps(kept, quiet, resets, av[:, i], sv[:, i], lam, f)
        x = np.where(boundary, -big, x)
        alarm |= _best_ending(x) >= n_i
    segment = np.cumsum(boundary, axis=1)
    out = np.zeros(lam.size, np.int64)
    for g in range(lam.size):
        seg = segment[g, alarm[g]]
        out[g] = 0 if seg.size == 0 else 1 + int(np.count_nonzero(np.diff(seg)))
    return out
