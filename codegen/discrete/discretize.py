"""Discretisation of residual filters and firmware biquads, realised for float32.

Every filter here has order <= 2 and is realised as one Direct-Form-I
second-order section with one numerator per input (a MISO biquad)::

    y[n] = sum_k (b0_k x_k[n] + b1_k x_k[n-1] + b2_k x_k[n-2]) + a1 y[n-1] + a2 y[n-2]

in the CMSIS-DSP sign convention (``a1 = -a1_scipy``, ``a2 = -a2_scipy``;
``(b0_k, b1_k, b2_k, a1, a2)`` is the CMSIS ``arm_biquad_cascade_df1_f32``
coefficient row of the term ``num_k/den``). A residual row
``r = sum_k num_k(s)/den(s) x_k`` shares one denominator, so one section
computes it, with its recursion acting on the (small) residual.

Methods (``s`` -> ``z``), with the sample time ``T`` (s):

* Tustin: ``s = K (1 - z^-1)/(1 + z^-1)``, ``K = 2/T`` or, pre-warped at
  ``w_p`` (rad/s), ``K = w_p / tan(w_p T/2)``; then ``H_d(e^{jwT}) =
  H(j K tan(wT/2))`` exactly. Computed in exact rational arithmetic from the
  parameter values (deterministic to the last bit), rounded once to float64.
  One ``K`` maps sums and products of filters onto sums and products, so
  relations between modelled blocks (decoupling) survive the map.
* ZOH: each row as a state space, ``A_d = exp(A T)``, held inputs (scipy).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import sympy as sp

from codegen.config.fdi import DISCRETIZATION_METHODS
from codegen.discrete.provenance import lag_source, lowpass_source, residual_source, transfer_source

METHODS = DISCRETIZATION_METHODS
MAX_ORDER = 2


class DiscretizationError(ValueError):
    """A filter that this realisation cannot carry (order > 2, bad method)."""


def exact_time(Ts):
    """A sample time as an exact Fraction: the decimal it prints as (0.001 -> 1/1000)."""
    return Ts if isinstance(Ts, Fraction) else Fraction(repr(float(Ts)))


def tustin_constant(Ts, prewarp_rad_s=None):
    """``K`` of ``s = K (1 - z^-1)/(1 + z^-1)`` as an exact Fraction (1/s)."""
    Ts = exact_time(Ts)
    if not prewarp_rad_s:
        return 2 / Ts
    w = float(prewarp_rad_s)
    if not 0 < w * float(Ts) < math.pi:
        raise DiscretizationError(f"pre-warping frequency {w} rad/s is not below Nyquist")
    return Fraction(w / math.tan(w * float(Ts) / 2))


def _poly_mul(p, q):
    out = [Fraction(0)] * (len(p) + len(q) - 1)
    for i, a in enumerate(p):
        for j, b in enumerate(q):
            out[i + j] += a * b
    return out


def _poly_pow(p, n):
    out = [Fraction(1)]
    for _ in range(n):
        out = _poly_mul(out, p)
    return out


def _bilinear(coeffs, n, K):
    """sum_j c_j s^j with s = K (1-w)/(1+w), times (1+w)^n; ascending in w = z^-1.
    ``coeffs`` descending, degree <= n."""
    out = [Fraction(0)] * (n + 1)
    deg = len(coeffs) - 1
    for i, c in enumerate(coeffs):
        j = deg - i
        if c == 0:
            continue
        term = _poly_mul(_poly_pow([Fraction(1), Fraction(-1)], j), _poly_pow([Fraction(1), Fraction(1)], n - j))
        for m, t in enumerate(term):
            out[m] += c * K**j * t
    return out


def _exact(value):
    val = sp.nsimplify(value) if not isinstance(value, (int, Fraction, sp.Rational)) else value
    if isinstance(val, sp.Rational):
        return Fraction(int(val.p), int(val.q))
    if isinstance(val, (int, Fraction)):
        return Fraction(val)
    raise DiscretizationError(f"coefficient {value!r} is not a number at the configured values")


def strip_leading_zeros(coeffs):
    """Drop leading zeros of a descending coefficient list (keep at least one)."""
    coeffs = list(coeffs)
    while len(coeffs) > 1 and coeffs[0] == 0:
        coeffs.pop(0)
    return coeffs


def tustin_row(numerators, denominator, K):
    """Exact Tustin map of ``num_k(s)/den(s)`` (descending exact coefficients).

    Returns ``(b, a)``: per input the ascending z^-1 numerator ``(b0, b1, b2)``
    and the CMSIS-signed ``(a1, a2)``, all Fractions, normalised to a0 = 1 and
    padded to order 2.
    """
    den = strip_leading_zeros([_exact(c) for c in denominator])
    n = len(den) - 1
    nums = [strip_leading_zeros([_exact(c) for c in num]) for num in numerators]
    if n > MAX_ORDER or any(len(p) - 1 > n for p in nums):
        raise DiscretizationError(f"order {n} (numerator degrees {[len(p) - 1 for p in nums]}) "
                                  f"is not a proper filter of order <= {MAX_ORDER}")
    a = _bilinear(den, n, K)
    a0 = a[0]
    if a0 == 0:
        raise DiscretizationError("Tustin map has a pole at z = infinity (den(K) = 0)")
    pad = [Fraction(0)] * (MAX_ORDER - n)
    b = [tuple(c / a0 for c in _bilinear(p, n, K)) + tuple(pad) for p in nums]
    a_cmsis = tuple(-c / a0 for c in a[1:]) + tuple(pad)
    return b, a_cmsis


def zoh_row(numerators, denominator, Ts):
    """Zero-order-hold map of a row ``num_k(s)/den(s)`` (float64, scipy).

    The row is realised as one observable state space driven by all inputs,
    ``A_d = exp(A T)``, ``B_d = int_0^T exp(A t) dt B``; returns ``(b, a)`` as
    :func:`tustin_row` (floats)."""
    from scipy.signal import cont2discrete, ss2tf, tf2ss

    den = [float(c) for c in strip_leading_zeros([_exact(c) for c in denominator])]
    n = len(den) - 1
    nums = [[float(c) for c in strip_leading_zeros([_exact(c) for c in num])] for num in numerators]
    if n > MAX_ORDER or any(len(p) - 1 > n for p in nums):
        raise DiscretizationError(f"order {n} is not a proper filter of order <= {MAX_ORDER}")
    pad = [0.0] * (MAX_ORDER - n)
    if n == 0:
        return [tuple([p[0] / den[0]] + pad) for p in nums], tuple(pad)
    b, a = [], None
    for p in nums:
        A, B, C, D = tf2ss(p, den)
        Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, C, D), float(Ts), method="zoh")
        num_d, den_d = ss2tf(Ad, Bd, Cd, Dd)
        num_d = np.atleast_2d(num_d)[0]
        a = den_d if a is None else a
        b.append(tuple(float(c) / float(den_d[0]) for c in num_d[-(n + 1):]) + tuple(pad))
    return b, tuple(-float(c) / float(a[0]) for c in a[1:]) + tuple(pad)


@dataclass(frozen=True)
class Section:
    """A MISO DF1 biquad ``y = sum_k Q_k(z) x_k`` (CMSIS signs, float64 design values).

    ``inputs``: signal names of the terms; ``b``: per input ``(b0, b1, b2)``;
    ``a``: ``(a1, a2)``; ``order``: order of the continuous filter;
    ``continuous``: ``(numerators, denominator)`` float64 descending in s, the
    filter this section discretises; ``symbolic``: that filter in symbols, for
    the C comments (:class:`codegen.discrete.provenance.FilterSource`, None
    when not known).
    """

    name: str
    inputs: tuple
    b: tuple
    a: tuple
    order: int
    continuous: tuple
    symbolic: object = None

    def float32(self):
        """``(b, a)`` rounded to float32: arrays of shape (n_inputs, 3) and (2,)."""
        return (np.array(self.b, dtype=np.float64).astype(np.float32),
                np.array(self.a, dtype=np.float64).astype(np.float32))

    def scipy_form(self, k, rounded=False):
        """``(b, a)`` of term ``k`` in scipy's convention (``a = [1, -a1, -a2]``)."""
        b, a = self.float32() if rounded else (np.array(self.b), np.array(self.a))
        return np.asarray(b[k], float), np.array([1.0, -float(a[0]), -float(a[1])])

    def frequency_response(self, k, w, Ts, rounded=False):
        """Discrete response of term ``k`` at ``w`` (rad/s): ``B(e^{-jwT})/A(e^{-jwT})``."""
        b, a = self.scipy_form(k, rounded)
        zi = np.exp(-1j * np.asarray(w, float) * Ts)
        return np.polyval(b[::-1], zi) / np.polyval(a[::-1], zi)


def _section(name, inputs, b, a, order, continuous, symbolic=None):
    return Section(name, tuple(inputs), tuple(tuple(float(c) for c in row) for row in b),
                   tuple(float(c) for c in a), int(order), continuous, symbolic)


def discretize_row(name, inputs, numerators, denominator, Ts, method="tustin", K=None, symbolic=None):
    """A :class:`Section` for ``r = sum_k num_k(s)/den(s) x_k`` (exact coefficient values).

    ``method``: "tustin" (``K`` from :func:`tustin_constant`, default ``2/T``) or "zoh";
    ``symbolic``: the filter in symbols (:mod:`codegen.discrete.provenance`).
    """
    if method not in METHODS:
        raise DiscretizationError(f"unknown discretisation method {method!r}; choose one of {list(METHODS)}")
    den = strip_leading_zeros([_exact(c) for c in denominator])
    order = len(den) - 1
    if method == "tustin":
        b, a = tustin_row(numerators, denominator, tustin_constant(Ts) if K is None else K)
    else:
        b, a = zoh_row(numerators, denominator, Ts)
    cont = (tuple(tuple(float(_exact(c)) for c in strip_leading_zeros(num)) for num in numerators),
            tuple(float(c) for c in den))
    return _section(name, inputs, b, a, order, cont, symbolic)


def parameter_values(model):
    """``{Symbol: exact value}`` of a model's configured parameters."""
    return {sym: par.value for sym, par in model.parameters.items() if par.value is not None}


def discretize_filter(filt, Ts, method="tustin", K=None):
    """Discretise a :class:`~codegen.fdi.bank.ResidualFilter` over its used inputs."""
    subs = parameter_values(filt.model)
    keep = [k for k, name in enumerate(filt.inputs) if name in filt.used_inputs]
    nums = [[sp.sympify(c, strict=True).subs(subs) for c in filt.numerators[k]] for k in keep]
    den = [sp.sympify(c, strict=True).subs(subs) for c in filt.denominator]
    return discretize_row(filt.name, [filt.inputs[k] for k in keep], nums, den, Ts, method, K,
                          residual_source(filt, keep, method))


def discretize_tf(name, source, expr, s, subs, Ts, method="tustin", K=None):
    """Discretise a SISO transfer function ``expr(s)`` (sympy) of signal ``source``."""
    num, den = sp.fraction(sp.cancel(sp.together(sp.sympify(expr, strict=True).subs(subs))))
    num_p, den_p = sp.Poly(num, s), sp.Poly(den, s)
    lead = den_p.LC()
    return discretize_row(name, [source], [[c / lead for c in num_p.all_coeffs()]],
                          [c / lead for c in den_p.all_coeffs()], Ts, method, K,
                          transfer_source(expr, s, subs, method))


def lowpass_section(name, source, fc_hz, q, Ts):
    """Biquad low-pass ``wc^2/(s^2 + (wc/q) s + wc^2)``, ``wc = 2 pi fc``, Tustin
    pre-warped at ``wc`` (the RBJ-cookbook low-pass: exact cut-off)."""
    wc = Fraction(2 * math.pi * float(fc_hz))
    q = Fraction(float(q))
    return discretize_row(name, [source], [[wc * wc]], [1, wc / q, wc * wc], Ts, "tustin",
                          tustin_constant(Ts, float(wc)), lowpass_source(fc_hz, q))


def lag_section(name, source, lag_s, delay_s, Ts, method="tustin", K=None):
    """A sensor's dynamics as a biquad: first-order lag ``lag_s`` and a delay
    ``delay_s`` by its first-order Pade approximant (s),

        H(s) = (1 - s d/2) / ((1 + s lag) (1 + s d/2)),   H(0) = 1,

    discretised as the residuals are (``method``, ``K``)."""
    lag, d = Fraction(repr(float(lag_s))), Fraction(repr(float(delay_s))) / 2
    den = [lag * d, lag + d, Fraction(1)]
    num = [-d, Fraction(1)]
    while den[0] == 0:
        den = den[1:]
    if num[0] == 0:
        num = num[1:]
    return discretize_row(name, [source], [num], den, Ts, method, K, lag_source(lag_s, delay_s, method))


# --- float32 rounding report ---------------------------------------------------

def _roots_asc(c):
    """Roots in z of ``c0 + c1 z^-1 + c2 z^-2`` (times z^2), trailing zeros dropped."""
    c = list(np.asarray(c, float))
    while len(c) > 1 and c[-1] == 0:
        c.pop()
    return np.sort_complex(np.roots(c)) if len(c) > 1 else np.array([], complex)


def _displacement(exact, rounded, Ts):
    """Largest |dz| and the equivalent |ds| (rad/s, ``s = ln(z)/T``) between root sets."""
    if len(exact) == 0:
        return 0.0, 0.0
    dz, ds = 0.0, 0.0
    for r in exact:
        j = int(np.argmin(np.abs(rounded - r)))
        dz = max(dz, float(abs(rounded[j] - r)))
        if abs(r) > 0 and abs(rounded[j]) > 0:
            ds = max(ds, float(abs(np.log(rounded[j]) - np.log(r))) / Ts)
    return dz, ds


@dataclass(frozen=True)
class RoundingReport:
    """Pole/zero displacement of a section after float32 rounding of its coefficients."""

    name: str
    poles: np.ndarray
    pole_dz: float
    pole_ds: float  # rad/s
    zero_dz: dict  # input -> |dz|
    zero_ds: dict  # input -> rad/s
    dc_gain_rel: dict  # input -> relative DC gain change (nan where the DC gain is 0)


def rounding_report(section, Ts):
    """Where the float32 coefficients move the poles and zeros of ``section``."""
    b64, a64 = np.array(section.b, float), np.array(section.a, float)
    b32, a32 = (x.astype(np.float64) for x in section.float32())
    den64 = np.array([1.0, -a64[0], -a64[1]])
    den32 = np.array([1.0, -a32[0], -a32[1]])
    p64, p32 = _roots_asc(den64), _roots_asc(den32)
    pdz, pds = _displacement(p64, p32, Ts)
    zdz, zds, dc = {}, {}, {}
    for k, name in enumerate(section.inputs):
        zdz[name], zds[name] = _displacement(_roots_asc(b64[k]), _roots_asc(b32[k]), Ts)
        g64 = b64[k].sum() / den64.sum()
        g32 = b32[k].sum() / den32.sum()
        dc[name] = float(abs(g32 - g64) / abs(g64)) if g64 != 0 else float("nan")
    return RoundingReport(section.name, p64, pdz, pds, zdz, zds, dc)
