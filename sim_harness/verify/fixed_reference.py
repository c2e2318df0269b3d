"""Bit-true Python model of the q31 firmware, written from the
:class:`codegen.discrete.qformats.FixedDesign` data (not from the C templates),
and the ctypes loader of the q31 host library.

Every operation of the C on int32/int64 integers, in numpy int64 (no value
can leave int64: ``sum |m| 2^31 + R < 2^63`` per section, checked by
:mod:`codegen.discrete.qformats`; ``>>`` is the arithmetic shift, floor division
by a power of two). Per sample and axis:

1. validity: ``lo <= code <= hi`` per raw reading, else invalid and the
   last valid stored value is held (0 before any); stored value
   ``sat32(code 2^g)``;
2. each section, ``s = 31 - p``, ``R = 2^(s-1)`` (nearest) or 0 (floor)::

       acc = sum_k (m_b0 x_k[n] + m_b1 x_k[n-1] + m_b2 x_k[n-2]) + A(Y1) + A(Y2)
       y   = sat32((acc + R) >> s)
       q31 kernel:   Y = y,                              A(Y) = m_a Y
       32x64 kernel: Y = clamp(acc) 2^(p+1) (Q63),       A(Y) = floor(Y m_a / 2^32)

   ``clamp`` limits ``acc`` to ``[-2^31 2^s, 2^31 2^s - 1]`` (the int32
   output range before the shift);
3. evaluation: ``|r| > t`` with the integer threshold ``t = floor(thr /
   scale)``, then the persistence counter and Table 2 as in
   :mod:`codegen.discrete.evaluation`. An adaptive threshold adds
   ``u = sat32((m_b |s| + A(U1) + R) >> s)``, a one-input section of step 2 on
   the magnitude ``|s|`` (int64) of its chain signal, output in the
   residual's format: ``t[n] = sat32(t + u[n])``; a rate term adds
   ``m_r min(|s'[n] - s'[n-1]|, 2^31 - 1)`` (``s'[-1] = 0``) to the accumulator;
   a shared one is ``t[n] = sat32(t + ((m u_j[n] + R) >> (31 - p)))`` on the
   term ``u_j`` of the residual it names (:class:`~codegen.discrete.qformats.QShare`). A start-up trim
   (:func:`sim_harness.verify.reference.trim_residuals`) sums the window's
   residuals exactly (int64 in the C), ``o = clamp((S + R) >> log2 M, -L, L)``
   with ``L = floor(limit / scale)``, and the residual is ``sat32(r - o)``.
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from codegen.discrete.qformats import QShare
from codegen.discrete.signal_chain import power_product
from sim_harness.verify.reference import first_difference, partner_reading, status_words, trim_limits, trim_residuals

I32_MIN, I32_MAX = -(2**31), 2**31 - 1


@dataclass
class FixedRun:
    """``residuals`` (n, n_res_total) int32, ``status`` (n, n_banks) uint32,
    ``signals`` (n, n_signals_total) int32: the batch layout of the C."""

    residuals: np.ndarray
    status: np.ndarray
    signals: np.ndarray

    def residuals_si(self, fixed):
        return self.residuals.astype(np.float64) * np.tile(fixed.residual_scales(), len(fixed.axes))

    def signals_si(self, fixed):
        return self.signals.astype(np.float64) * np.tile(fixed.signal_scales(), len(fixed.axes))


def _round_const(shift, rounding):
    return (1 << (shift - 1)) if rounding == "nearest" else 0


def _delayed(x, k):
    out = np.zeros_like(x)
    if k:
        out[k:] = x[:-k]
    else:
        out[:] = x
    return out


def run_sections(sections, inputs, rounding):
    """Outputs (n, m) int64 of ``sections`` (QSection list), ``inputs[i]``
    the list of int64 input columns of section i."""
    n = inputs[0][0].shape[0]
    m = len(sections)
    fir = np.zeros((n, m), np.int64)
    for i, (q, xs) in enumerate(zip(sections, inputs)):
        for row, x in zip(q.b, xs):
            for j in range(3):
                if row[j]:
                    fir[:, i] += np.int64(row[j]) * _delayed(x, j)
    shift = np.array([31 - q.postshift for q in sections], np.int64)
    rnd = np.array([_round_const(31 - q.postshift, rounding) for q in sections], np.int64)
    a1 = np.array([q.a[0] for q in sections], np.int64)
    a2 = np.array([q.a[1] for q in sections], np.int64)
    ext = np.array([q.kernel == "32x64" for q in sections])
    lo = np.array([I32_MIN * (1 << int(s)) for s in shift], np.int64)
    hi = np.array([I32_MAX * (1 << int(s)) + (1 << int(s)) - 1 for s in shift], np.int64)
    up = np.array([1 << (q.postshift + 1) for q in sections], np.int64)
    out = np.empty((n, m), np.int64)
    recursive = (a1 != 0) | (a2 != 0)
    if not recursive.any():
        return np.clip((fir + rnd) >> shift, I32_MIN, I32_MAX)
    y1 = np.zeros(m, np.int64)
    y2 = np.zeros(m, np.int64)
    mask = np.int64(0xFFFFFFFF)

    def feedback(Y, a):
        wide = (((Y & mask) * a) >> 32) + (Y >> 32) * a
        return np.where(ext, wide, Y * a)

    for k in range(n):
        acc = fir[k] + feedback(y1, a1) + feedback(y2, a2)
        y = np.clip((acc + rnd) >> shift, I32_MIN, I32_MAX)
        out[k] = y
        y2 = y1
        y1 = np.where(ext, np.clip(acc, lo, hi) * up, y)
    return out


def _validated(fixed, codes):
    """Validity flags and held stored values (int64) of raw codes (n, n_raw_total)."""
    codes = np.asarray(codes, np.int64)
    valid = np.empty(codes.shape, bool)
    stored = np.empty(codes.shape, np.int64)
    n = np.arange(codes.shape[0])
    col = 0
    for k in range(len(fixed.axes)):
        for fmt in fixed.inputs:
            x = codes[:, col]
            valid[:, col] = (x >= fmt.lo_code[k]) & (x <= fmt.hi_code[k])
            last = np.maximum.accumulate(np.where(valid[:, col], n, -1))
            held = np.where(last >= 0, x[np.maximum(last, 0)], 0)
            stored[:, col] = np.clip(held * (1 << fmt.shift), I32_MIN, I32_MAX)
            col += 1
    return valid, stored


def fixed_input_map(m, q, x, o):
    """Bit-true q31 input map (:func:`codegen.discrete.qformats.q31_map`) of the
    stored reading ``x`` with partner ``o`` (int64 arrays): ``mul(a, b) =
    floor(a b / 2^31)`` builds each monomial (signal_chain.power_product)."""
    x, o = np.asarray(x, np.int64), np.asarray(o, np.int64)
    mul = lambda a, b: (a * b) >> 31  # noqa: E731
    mant = list(q.b[0]) + list(q.a)
    y = x >> q.map_shift
    for mk, (_, p, qq) in zip(mant, m.terms):
        y = y + ((mk * power_product(x, o, p, qq, mul)) >> (31 - q.postshift))
    return np.clip(y, I32_MIN, I32_MAX)


def run_fixed(fixed, codes, status=True, rounding=None):
    """Bit-true execution of the q31 firmware on integer codes ``(n, n_raw_total)``."""
    rounding = rounding or fixed.settings.rounding
    design = fixed.design
    codes = np.asarray(codes, np.int64)
    if codes.ndim != 2 or codes.shape[1] != len(design.raw_inputs):
        raise ValueError(f"codes must be (n, {len(design.raw_inputs)}) in design.raw_inputs order")
    valid, stored = _validated(fixed, codes)
    nraw = len(fixed.inputs)
    sig = {}
    for k, (ax, fax) in enumerate(zip(design.axes, fixed.axes)):
        for j, name in enumerate(ax.chain.raw_inputs):
            sig[(ax.name, name)] = stored[:, k * nraw + j]
    depth = max(len(ax.chain.levels()) for ax in design.axes)
    for lev in range(depth):
        secs, ins, keys = [], [], []
        for ax, fax in zip(design.axes, fixed.axes):
            q_of = {q.name: q for q in fax.derived}
            levels = ax.chain.levels()
            for d in (levels[lev] if lev < len(levels) else ()):
                if d.role == "map":
                    q = q_of[d.name]
                    o = partner_reading(design, ax.name, d.section, sig,
                                        lambda k, x, q=q: np.clip((q.partner_q[k][0] * x) >> (31 - q.partner_q[k][1]),
                                                                  I32_MIN, I32_MAX))
                    sig[(ax.name, d.name)] = fixed_input_map(d.section, q, sig[(ax.name, d.source)], o)
                    continue
                secs.append(q_of[d.name])
                ins.append([sig[(ax.name, d.source)]])
                keys.append((ax.name, d.name))
        if secs:
            y = run_sections(secs, ins, rounding)
            sig.update({key: y[:, i] for i, key in enumerate(keys)})
    secs, ins = [], []
    for ax, fax in zip(design.axes, fixed.axes):
        for q in fax.residuals:
            secs.append(q)
            ins.append([sig[(ax.name, s)] for s in ax.chain.routes[q.name]])
    res, window = trim_residuals(design, run_sections(secs, ins, rounding), valid, fixed_trims(fixed), rounding)
    signals = np.column_stack([sig[key] for key in design.signals]).astype(np.int32)
    status = status_words(design, res, valid, fixed_threshold_traces(fixed, signals, rounding),
                          fixed_noise_levels(fixed), window) if status else None
    return FixedRun(res.astype(np.int32), status, signals)


def fixed_trims(fixed):
    """Per residual column: ``(StartupTrim, integer limit)`` or None."""
    limits = [t for fax in fixed.axes for t in (fax.trim_limits or (0,) * len(fax.residuals))]
    return [None if item is None else (item[0], lim) for item, lim in zip(trim_limits(fixed.design, float), limits)]


def fixed_threshold_traces(fixed, signals, rounding=None):
    """Integer threshold of every residual column (batch order): a scalar, or
    an ``(n,)`` int64 array for an adaptive one; ``signals`` (n, n_signals
    total) integers in the batch layout."""
    rounding = rounding or fixed.settings.rounding
    col = {key: j for j, key in enumerate(fixed.design.signals)}
    out, secs, ins, where, shared = [], [], [], [], []
    for fax in fixed.axes:
        first = len(out)
        for t, q in zip(fax.thresholds, fax.adaptive or (None,) * len(fax.thresholds)):
            out.append(t)
            if isinstance(q, QShare):
                shared.append((len(out) - 1, first + q.share, q))
            elif q is not None:
                secs.append(q)
                ins.append([np.abs(np.asarray(signals[:, col[(fax.name, q.inputs[0])]], np.int64))]
                           + [np.minimum(np.abs(first_difference(np.asarray(signals[:, col[(fax.name, name)]],
                                                                             np.int64))), I32_MAX)
                              for name in q.inputs[1:]])
                where.append(len(out) - 1)
    if secs:
        u = dict(zip(where, run_sections(secs, ins, rounding).T))
        for i, m in u.items():
            out[i] = np.clip(out[i] + m, I32_MIN, I32_MAX)
        for i, j, q in shared:   # t_i = sat32(t_i + ((m u_j + R) >> (31 - p)))
            s = 31 - q.postshift
            out[i] = np.clip(out[i] + ((np.int64(q.mantissa) * u[j] + _round_const(s, rounding)) >> s),
                             I32_MIN, I32_MAX)
    return out


def fixed_noise_levels(fixed):
    """Per residual column the noise test's ``w^2`` in the residual's integer
    units (:attr:`FixedAxis.noise_levels`), None without one."""
    return [v for fax in fixed.axes for v in (fax.noise_levels or (None,) * len(fax.residuals))]


# --- the C side ------------------------------------------------------------------

class _Header(ctypes.Structure):
    _fields_ = [("schema_version", ctypes.c_uint32), ("digest", ctypes.c_char * 65)]


class FixedLibrary:
    """The generated q31 FDI in a host shared library (``lib<prefix>.so``)."""

    def __init__(self, path, fixed, prefix):
        self.fixed = fixed
        self.lib = ctypes.CDLL(str(Path(path)))
        self.prefix = prefix
        header = _Header.in_dll(self.lib, f"{prefix}_coefficients")
        if header.digest.decode() != fixed.design.digest:
            raise RuntimeError(f"{path}: digest does not match the design: rebuild the library")
        size = getattr(self.lib, f"{prefix}_state_size")
        size.restype = ctypes.c_uint32
        self.state = ctypes.create_string_buffer(int(size()))
        self._init = getattr(self.lib, f"{prefix}_init")
        self._batch = getattr(self.lib, f"{prefix}_batch")
        self._batch.restype = None

    def run(self, codes):
        """Residuals, status words and signals (integers) of raw ``codes``."""
        d = self.fixed.design
        x = np.ascontiguousarray(np.clip(codes, I32_MIN, I32_MAX), dtype=np.int32)
        n = x.shape[0]
        res = np.empty((n, len(d.residuals)), np.int32)
        status = np.empty((n, len(d.banks)), np.uint32)
        sig = np.empty((n, len(d.signals)), np.int32)
        self._init(self.state)
        ptr = [np.ctypeslib.ndpointer(dtype=t, flags="C_CONTIGUOUS") for t in (np.int32, np.uint32)]
        self._batch.argtypes = [ctypes.c_void_p, ptr[0], ctypes.c_uint32, ptr[0], ptr[1], ptr[0]]
        self._batch(self.state, x, n, res, status, sig)
        return FixedRun(res, status, sig)
