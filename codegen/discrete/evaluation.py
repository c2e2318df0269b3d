"""Residual evaluation (the ``[fdi]`` settings it reads: :mod:`codegen.config.fdi`): the
decision logic of a bank (Table 2 as bit masks), and the status word.

Per residual ``i`` and sample ``n`` (persistence counter ``c_i``, limit ``N_i``,
threshold ``t_i``)::

    inhibited_i : c_i = 0, fired_i = 0
    |r_i| > t_i : c_i = min(c_i + 1, N_i); fired_i = 1 if c_i == N_i
    otherwise   : c_i = max(c_i - 1, 0);   fired_i = 0 if c_i == 0

an up/down counter: a residual fires after ``N_i`` net samples over its
threshold and releases after as many under it.

Fast count (``[fdi.residuals.<name>] fast = {ratio, step}`` = ``R, K``,
optional): a sample with ``|r_i| > R t_i`` steps ``c_i`` up by ``K``
instead of 1 (``R`` a power of two: ``R t_i`` is exact in float32 and q31),
so a large fault fires in ``ceil(N_i / K)`` samples.

Noise test (``[fdi.residuals.<name>] noise = {level, window}`` = ``w, W``,
optional; :class:`~codegen.config.fdi.NoiseTest`): a variance test for noise
faults, which leave a residual's mean alone but not the spread of its
sample-to-sample change. With ``d_n = r_n - r_{n-1}`` (``r_{-1} = 0``)::

    e_n = min(d_n^2, 16 w^2)                        (one step counts at most 16 w^2)
    v_n = v_{n-1} + (e_n - v_{n-1}) / W             (float32; q31: (v - (v >> k)) + (e >> k))
                                                    (v = 0 at init and while inhibited)

(``W = 2^k``: an exact scaling in float32, a right shift of the unsigned
64-bit ``v`` and ``e`` in q31, where ``e - v`` could be negative; :func:`noise_statistic`), and a sample with
``v_n > w^2`` counts as over the threshold: the persistence counter then
treats it like ``|r_i| > t_i``, so a noise fault fires the residuals a bias
on the same signal fires (the decision table holds for any fault signal
shape) and releases ``N_i`` samples after ``v`` falls back under ``w^2``.
The clip keeps one step of the residual (a bias that appears or clears)
from holding ``v`` up for seconds, and bounds the release after a strong
noise fault to ``ln(16) W T``. ``W`` sets the delay (``v`` follows a step in
the noise variance with the time constant ``W T``); ``w`` is designed, like
``t_i``, from fault-free time (:mod:`tvcfdi.campaign.thresholds`). With the
quiet test, a residual whose ``v`` is above ``w^2 / 4`` (rms change over
half its level, :func:`noise_quiet_level`) is not quiet: noise statistics
rise slowly and together, so a residual half-way to its level is on its way
to fire.

Adaptive threshold (``[fdi.residuals.<name>] adaptive = {signal, gain,
lowpass_hz[, rate_signal, rate_gain]}``, optional): for model error that
grows with the motion the threshold is a floor plus a filtered magnitude of
a chain signal ``s`` and, optionally, of the first difference of a chain
signal ``s'`` (same axis; a gain spread leaves an error ``~ |s|``, a sensor
lag spread ``dlag ds/dt``)::

    m_n = p m_{n-1} + (1 - p) (g |s_n| + g_r |s'_n - s'_{n-1}| / T),   p = exp(-2 pi f_c T)
    t_n = t_i + m_n                                      (m_{-1} = 0, s'_{-1} = 0)

(one pole, DC gain 1, the matched discretisation of ``w_c/(s + w_c)``); the
C keeps ``m_n`` as its state, ``m_n = (b |s_n| + b_r |s'_n - s'_{n-1}|) + a m_{n-1}``
(coefficients ``b = g (1 - p)``, ``b_r = g_r (1 - p) / T``, ``a = p``; without a
rate term ``m_n = b |s_n| + a m_{n-1}``). The first difference reads ``s'``'s
delay line; after init its previous sample is 0, a step the 300-sample
inhibit outlasts.
Without ``adaptive`` the threshold is the fixed ``t_i`` and the C is the same
as before the option existed. A residual is inhibited for
``inhibit_samples`` samples after init and after any invalid sample of a raw
input it depends on (the held value's step must settle).

Start-up trim (``[fdi.residuals.<name>] trim = {samples, limit}`` = ``M, L``,
optional; :class:`~codegen.config.fdi.StartupTrim`): removes a constant
offset of the residual measured at start-up (a sensor's systematic bias; cf.
the IMU's start-up calibration, Remark 5 of the paper)::

    window : the first M samples at which no input of residual i is inhibited,
             counted from init (bank init, the firmware's reset); the residual
             is inhibited (c_i = 0, its inhibited bit set) and
             S = sum of the raw r_i[n] over the window
    offset : o_i = clamp(S / M, -L, +L)   at the window's last sample (0 before)
    after  : the residual reported and evaluated is r_i[n] - o_i

``M`` is a power of two: ``S / M`` is exact in float32 (``S`` summed in
float32, sample by sample) and a shift in q31 (``S`` summed exactly in int64,
``(S + R) >> log2 M`` with ``R`` of ``[fixedpoint] rounding``,
:func:`trim_offset`); the q31 ``L`` is ``floor(L / scale)``, ``r - o``
saturated to int32. A NaN mean (no valid input gives one) leaves ``o = 0``.
An inhibited input during the window (an invalid reading) restarts it
(``S = 0``, ``M`` samples again); once ``o_i`` is set, a later invalid-input
inhibit keeps it: the trim runs once per init. The clamp bounds what is
absorbed: a fault already present at start-up that moves the mean beyond ``L``
still leaves ``|mean| - L`` in the residual; one within ``L`` is absorbed (the
residual reads it as zero) until the next init. Without ``trim`` the residual
is the raw one and the C is the same as before the option existed.

The fired pattern ``p`` (bit ``i`` = residual ``i`` of the bank) is then
classified against the decision table: fault ``k`` matches when
``must_k <= p <= may_k`` (``must_k``: entries 1, ``may_k``: entries 1 or -1).

============  =====  =========================================================
state         value  when
============  =====  =========================================================
HEALTHY       0      nothing fired
DETECTED      1      fired, no row matches, but ``p <= may_k`` for some fault
                     (consistent with one fault still developing); or one row
                     matches but is not yet confident (isolation hold, quiet test)
ISOLATED      2      exactly one row matches: the fault index is set
NOT_ISOLABLE  3      several rows match, or ``p`` fits no single fault
                     (several faults: weak isolation, Table 2)
INHIBITED     4      some residual of the bank is inhibited (warm-up, invalid input)
============  =====  =========================================================

Isolation hold (``[fdi] isolation_hold_samples`` = ``H``, default 0): a bank
reports "isolated" only once its fired pattern has been unchanged for ``H``
samples; before, the state is "detected" (fault index 15, MULTIPLE kept).
Residuals of one fault cross their thresholds at different times, so a
pattern seen on its way to the final one names no fault.

Quiet test (``[fdi] quiet_fraction`` = ``q`` in [0, 1), default 0: off): a
pattern that isolates fault ``k`` reads "isolated" only while every residual
outside ``may_k`` (its *doubt mask*, :meth:`DecisionLogic.doubt_mask`) is
quiet::

    quiet_i : not inhibited, c_i = 0, |r_i| < q t_i, v_i <= w_i^2 / 4 (with a
              noise test), and residual i has not fired since the bank last
              had nothing fired (the episode)

A residual under its threshold but above ``q t_i``, or whose counter is
still above 0, is about to fire or has just released: the pattern may be
on its way to another fault's row (a fault that fires every residual of a
bank but hovers at the thresholds fires them one at a time), so the bank
says "detected" (fault 15, MULTIPLE kept) instead of naming ``k``. A
residual that fired earlier in the episode and that ``k`` cannot explain
says the same: two faults whose effects cancel in one residual (y_a drift +
beta stuck in r1p_MA) leave, once it releases, the pattern of a third.
The episode memory (``seen``, a mask per bank) clears when no residual of
the bank is fired. A doubt
also restarts the hold count: "isolated" needs ``H`` samples of an unchanged
pattern *and* quiet doubted residuals. ``q t`` is the float32 product
``q * t`` in the float build and ``(t round(q 2^31)) >> 31`` in the q31 one
(:func:`quiet_level`), of the same threshold (fixed or adaptive) the counter
compares with. The test depends on the decision table only (any model's
``must``/``may`` masks); with ``q = 0`` the C is the same as before it existed.

Nothing latches: the status follows the counters, and a fault that clears
releases its residuals after their persistence.

Status word (uint32): bits 0-2 state, bit 3 MULTIPLE, bits 4-7 fault index
(15: none), bits 8-15 fired mask, bits 16-23 invalid raw inputs of the axis
at this sample, bits 24-31 inhibited residual mask.

MULTIPLE is set when the fired pattern is also explained by two or more
simultaneous modelled faults (a set ``K`` with ``OR must_K <= p <= OR may_K``):
e.g. a fault on the "healthy" second current sensor fires r1_PS and r2_PS,
and so do f1_PS and f2_PS together (Fig. 16 after 20 s). ISOLATED with
MULTIPLE reads "this fault, or several faults at once".
"""
from __future__ import annotations

import functools
import itertools
import math
import operator
from dataclasses import dataclass

import numpy as np

from codegen.config import ConfigError
from codegen.config.fdi import AdaptiveThreshold, SharedAdaptive

HEALTHY, DETECTED, ISOLATED, NOT_ISOLABLE, INHIBITED = range(5)
STATE_NAMES = ("healthy", "detected", "isolated", "not_isolable", "inhibited")
NO_FAULT = 15
MAX_RESIDUALS_PER_BANK = 8
MAX_RAW_INPUTS_PER_AXIS = 8
MAX_FAULTS_PER_BANK = 15
STATUS_FIELDS = {  # name -> (shift, width)
    "state": (0, 3), "multiple": (3, 1), "fault": (4, 4), "fired": (8, 8), "invalid": (16, 8), "inhibited": (24, 8),
}


def status_field(word, name):
    """A field of status word(s) (int or uint32 array)."""
    shift, width = STATUS_FIELDS[name]
    return (np.asarray(word, dtype=np.uint64) >> shift) & ((1 << width) - 1)


def pack_status(state, fault, fired, invalid, inhibited, multiple=0):
    """Status word(s) from fields (ints or integer arrays)."""
    out = np.zeros(np.broadcast(state, fault, fired, invalid, inhibited, multiple).shape,
                   dtype=np.uint64)
    for name, val in (("state", state), ("fault", fault), ("fired", fired), ("invalid", invalid),
                      ("inhibited", inhibited), ("multiple", multiple)):
        out |= np.asarray(val, dtype=np.uint64) << STATUS_FIELDS[name][0]
    return out.astype(np.uint32)


def check_coverage(settings, residual_names, raw_inputs, where):
    """Every residual needs limits and every raw input a validity range."""
    missing = [n for n in residual_names if n not in settings.residuals]
    if missing:
        raise ConfigError(f"{where} [fdi.residuals]: no threshold/persistence for {missing}")
    missing = [n for n in raw_inputs if n not in settings.input_range]
    if missing:
        raise ConfigError(f"{where} [fdi.input_range]: no validity range for {missing}")


def check_adaptive(settings, banks, signals, where):
    """The signals of every adaptive threshold are chain signals of the axis;
    a shared one (``share``) names another residual of its bank
    (``banks``: residual names per bank) that has its own adaptive term."""
    for names in banks:
        for name in names:
            ad = settings.residuals[name].adaptive
            loc = f"{where} [fdi].residuals.{name}.adaptive"
            if ad is None:
                continue
            if isinstance(ad, SharedAdaptive):
                own = [n for n in names if n != name and isinstance(settings.residuals[n].adaptive,
                                                                   AdaptiveThreshold)]
                if ad.share not in own:
                    raise ConfigError(f"{loc}.share: {ad.share!r} is not a residual of the same bank with its "
                                      f"own adaptive term; choose one of {own}")
                continue
            for key, sig in zip(("signal", "rate_signal"), ad.signals):
                if sig not in signals:
                    raise ConfigError(f"{loc}.{key}: {sig!r} is not a signal of the chain; "
                                      f"choose one of {list(signals)}")


@dataclass(frozen=True)
class DecisionLogic:
    """Table 2 of one bank as bit masks over its residuals (bit i = residual i)."""

    residuals: tuple
    faults: tuple
    must: tuple  # per fault: residuals with a steady response (entry 1)
    may: tuple  # per fault: residuals with any response (entry 1 or -1)
    modelled: tuple

    def classify(self, pattern):
        """``(state, fault index)`` of a fired pattern (int); see the module table."""
        if pattern == 0:
            return HEALTHY, NO_FAULT
        hits = [k for k, (m, y) in enumerate(zip(self.must, self.may))
                if pattern & m == m and pattern & ~y == 0]
        if len(hits) == 1:
            return ISOLATED, hits[0]
        if not hits and any(pattern & ~y == 0 for y in self.may):
            return DETECTED, NO_FAULT
        return NOT_ISOLABLE, NO_FAULT

    def doubt_mask(self, pattern):
        """The residuals that must be quiet for ``pattern`` to read "isolated":
        those outside ``may_k`` of the one fault ``k`` it matches (0 if the
        pattern isolates nothing)."""
        state, k = self.classify(pattern)
        if state != ISOLATED:
            return 0
        return ((1 << len(self.residuals)) - 1) & ~self.may[k]

    def multiple(self, pattern):
        """1 if two or more modelled faults together explain the pattern, else 0."""
        faults = [k for k, m in enumerate(self.modelled) if m and self.must[k]]
        for size in range(2, len(faults) + 1):
            for group in itertools.combinations(faults, size):
                must = functools.reduce(operator.or_, (self.must[k] for k in group))
                may = functools.reduce(operator.or_, (self.may[k] for k in group))
                if pattern & must == must and pattern & ~may == 0:
                    return 1
        return 0

    def table(self):
        """``(state, fault, multiple)`` arrays indexed by every pattern 0 .. 2^n - 1."""
        pairs = [self.classify(p) for p in range(1 << len(self.residuals))]
        return (np.array([s for s, _ in pairs], dtype=np.uint32),
                np.array([f for _, f in pairs], dtype=np.uint32),
                np.array([self.multiple(p) for p in range(1 << len(self.residuals))], dtype=np.uint32))


def quiet_q31(fraction):
    """``round(q 2^31)``: the Q31 mantissa of ``[fdi] quiet_fraction`` (q in [0, 1))."""
    return min(int(round(fraction * 2.0**31)), 2**31 - 1)


def quiet_level(threshold, fraction):
    """``q t``, the level a residual must stay under to be quiet, as the C
    computes it: the float32 product ``q * t`` for a float32 threshold, and
    ``(t m) >> 31`` (``m`` = :func:`quiet_q31`) for an integer one (q31
    build); ``threshold`` a scalar or an ``(n,)`` trace."""
    t = np.asarray(threshold)
    if t.dtype.kind in "iu":
        return (t.astype(np.int64) * quiet_q31(fraction)) >> 31
    return np.float32(fraction) * t.astype(np.float32)


def fast_level(threshold, ratio):
    """``R t``, the level over which a sample takes a fast count's step, as the C
    computes it: exact, since ``R`` is a power of two (the float product in the
    threshold's float type, an int64 product of an integer threshold)."""
    t = np.asarray(threshold)
    if t.dtype.kind in "iu":
        return t.astype(np.int64) * np.int64(ratio)
    return t.dtype.type(ratio) * t


#: one sample's squared change counts at most NOISE_CLIP w^2 in the noise test
NOISE_CLIP = 16


def noise_level(level, scale=None):
    """``w^2``, the level the C compares ``v`` with: the float32 of ``w^2``
    (float build), or ``floor((w / scale)^2)`` of a residual in integer units
    of ``scale`` (q31 build)."""
    if scale is None:
        return np.float32(level * level)
    return int(math.floor((level / scale) ** 2))


def noise_quiet_level(level):
    """``w^2 / 4``, over which the quiet test counts a residual's noise statistic
    loud, as the C computes it from :func:`noise_level`: exact (``0.25 * w^2``
    in float32, ``w^2 >> 2`` of the integer level)."""
    if isinstance(level, (int, np.integer)):
        return int(level) >> 2
    return np.float32(0.25) * np.float32(level)


def noise_statistic(r, inhibited, shift, level):
    """``v_n`` of the noise test (module docstring) as the C computes it, for a
    residual trace ``r`` (float32, or integers of the q31 build) with
    ``W = 2^shift`` and ``level`` = :func:`noise_level` (``w^2`` in the same
    arithmetic; the clip is ``NOISE_CLIP`` times it, exact); reset to 0 on
    ``inhibited`` samples (after the update, as the C does: the previous
    sample is kept). float32 trace, or uint64 for an integer residual
    (``min(d^2, clip) >> k`` on the exact square, which is below 2^64)."""
    r = np.asarray(r)
    out = np.empty(r.size, np.uint64 if r.dtype.kind in "iu" else np.float32)
    inh = np.asarray(inhibited, bool).tolist()
    if r.dtype.kind in "iu":
        clip = int(level) * NOISE_CLIP
        prev, v = 0, 0
        for n, x in enumerate(r.tolist()):
            d = x - prev
            prev = x
            v = 0 if inh[n] else (v - (v >> shift)) + (min(d * d, clip) >> shift)
            out[n] = v
        return out
    w = np.float32(2.0 ** -shift)
    clip = np.float32(NOISE_CLIP) * np.float32(level)
    prev, v = np.float32(0), np.float32(0)
    with np.errstate(over="ignore", invalid="ignore"):
        for n, x in enumerate(r.astype(np.float32)):
            d = x - prev
            prev = x
            v = np.float32(0) if inh[n] else v + (np.fmin(d * d, clip) - v) * w   # fmin: C's fminf
            out[n] = v
    return out


def trim_offset(total, samples, limit, rounding="nearest"):
    """``o = clamp(S / M, -L, +L)`` of a start-up trim as the C computes it
    (module docstring): ``total`` the window's sum ``S`` as a float32 or
    float64 scalar (``S / M`` in that type, exact; a NaN mean gives 0) or a
    Python/numpy integer (q31: ``(S + R) >> log2 M``, ``R = 2^(log2 M - 1)``
    for "nearest", 0 for "floor"; ``limit`` the integer ``L`` code)."""
    if isinstance(total, (int, np.integer)):
        k = int(samples).bit_length() - 1
        mean = (int(total) + ((1 << (k - 1)) if rounding == "nearest" else 0)) >> k
        return max(-int(limit), min(int(limit), mean))
    ftype = type(total)
    mean = total / ftype(samples)
    lim = ftype(limit)
    if mean > lim:
        return lim
    if mean < -lim:
        return -lim
    return mean if abs(mean) <= lim else ftype(0.0)


def decision_logic(table):
    """Bit masks from a :class:`~codegen.fdi.analysis.DecisionTable`."""
    n = len(table.residuals)
    if n > MAX_RESIDUALS_PER_BANK or len(table.faults) > MAX_FAULTS_PER_BANK:
        raise ConfigError(f"bank of {n} residuals and {len(table.faults)} faults exceeds the status "
                          f"word ({MAX_RESIDUALS_PER_BANK} residuals, {MAX_FAULTS_PER_BANK} faults)")
    must = tuple(sum(1 << i for i, e in enumerate(row) if e == 1) for row in table.entries)
    may = tuple(sum(1 << i for i, e in enumerate(row) if e != 0) for row in table.entries)
    return DecisionLogic(tuple(table.residuals), tuple(table.faults), must, may, tuple(table.modelled))
