"""Fixed-point (Q31) realisation of a :class:`~codegen.discrete.design.FirmwareDesign`.

Plain data for the q31 emitter and the bit-true model
(:mod:`sim_harness.verify.fixed_reference`); no C and no templates here.

Integer inputs
    raw reading ``j`` arrives as an integer code, ``x_SI = code * lsb_j``
    (``[fixedpoint.inputs]`` of the configuration: ADC codes, encoder counts,
    scaled serial words). The firmware stores it as ``code * 2^g_j``, ``g_j``
    the largest shift with ``max|code| * 2^g_j <= 2^31 - 1`` over the
    validity range: no headroom needed, the validity check bounds it.

Q format per signal
    a chain signal derived from raw reading ``j`` has scale
    ``lsb_j * 2^-f`` (SI per integer), a residual ``2^-f`` residual units.
    ``f`` is the largest integer with ``bound * 2^headroom <= 2^31 - 1`` in
    integer units, the bound being worst case: for ``y = sum_k H_k x_k``,
    ``|y| <= sum_k ||h_k||_1 max|x_k|`` (l1 norm of each term's impulse
    response times its input's bound), so no input sequence inside the
    validity ranges can overflow a signal.

Coefficients (CMSIS-DSP ``arm_biquad_cascade_df1_q31`` convention)
    in the integer domain a term's numerator is ``c = b * scale_x/scale_y``
    and the denominator ``a`` (CMSIS signs). One post-shift ``p`` per
    section makes every ``|c| / 2^p < 1``; mantissas
    ``m = round(c 2^(31-p))`` (Q31). Per sample::

        acc = sum m_b x (64 bit) + A(y1) + A(y2)
        y   = sat32((acc + R) >> (31 - p)),   R = 2^(30-p) (nearest) or 0 (floor)

    kernel "q31": the state is ``y`` and ``A(y) = m_a y`` (CMSIS DF1 q31);
    kernel "32x64": the state is ``Y = acc 2^(p+1)`` (Q63, unrounded) and
    ``A(Y) = floor(Y m_a / 2^32)`` (CMSIS ``arm_biquad_cas_df1_32x64_q31``).
    The 32x64 kernel is chosen where the recursion amplifies its own
    rounding, ``||1/A||_1 > extended_noise_gain`` (poles near z = 1).

Checks: quantised poles inside ``|z| < 1`` and moved by less than
``pole_margin`` of their distance to the unit circle; ``sum |m| < 2^32`` per
section (the accumulator cannot overflow, whatever the int32 operands);
post-shift ``<= 30``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from codegen.config import ConfigError
from codegen.config.fdi import SharedAdaptive
from codegen.config.fixedpoint import FixedSettings
from codegen.discrete.evaluation import NOISE_CLIP, noise_level

Q31_MAX = 2**31 - 1


class FixedPointError(ValueError):
    """The design cannot be realised in the requested fixed-point format."""


@dataclass(frozen=True)
class InputFormat:
    """Raw reading: ``x_SI = code * lsb``; stored ``code * 2^shift``; valid codes per axis."""

    name: str
    lsb: float
    shift: int
    lo_code: tuple  # per axis
    hi_code: tuple

    @property
    def scale(self):
        """SI per stored integer."""
        return self.lsb * 2.0**-self.shift


@dataclass(frozen=True)
class QSection:
    """One section of one axis in Q31: mantissas ``b`` (n_in x 3), ``a`` (2),
    post-shift, kernel, and the scaling/quality figures for the report."""

    name: str
    kind: str  # "derived" or "residual"
    inputs: tuple  # chain signal names
    b: tuple
    a: tuple
    postshift: int
    kernel: str  # "q31" or "32x64"
    scale: float  # SI per output integer
    frac: int  # f of the output format
    bound: float  # worst-case |y| (SI)
    acc_bound: int
    coef_error: float  # max relative coefficient error
    dc_error: float  # max relative DC-gain error of a term
    pole_radius: float  # design
    pole_dz: float  # quantised - design
    noise_gain_l1: float  # ||1/A||_1
    noise_rms: float  # SI, own output rounding (nearest)
    observed: float = float("nan")  # filled by :func:`observed_headroom`
    map_shift: int = 0  # input map (kind "map"): y = (x >> map_shift) + sum terms (q31_map)
    partner_q: tuple = ()  # input map: per partner reading (mantissa, post-shift) into the map reading's format

    @property
    def headroom_db(self):
        """Full scale over the worst-case bound."""
        return 20 * math.log10(Q31_MAX * self.scale / self.bound) if self.bound > 0 else float("inf")


@dataclass(frozen=True)
class FixedAxis:
    name: str
    derived: tuple  # QSection per chain.derived
    residuals: tuple  # QSection per residual (bank order)
    thresholds: tuple  # integer thresholds per residual
    adaptive: tuple = ()  # per residual: QSection of its adaptive threshold term, a QShare, or None
    noise_levels: tuple = ()  # per residual: the noise test's w^2 in integer units squared, or None
    trim_limits: tuple = ()  # per residual: integer start-up trim limit floor(L / scale) (0: no trim)


@dataclass(frozen=True)
class FixedDesign:
    """The q31 realisation: the float design plus formats and mantissas."""

    design: object
    settings: FixedSettings
    inputs: tuple  # InputFormat per raw input of an axis
    axes: tuple

    @property
    def arith(self):
        return "q31"

    def signal_scales(self):
        """SI per integer of every chain signal of an axis (raw first, then derived)."""
        ax = self.axes[0]
        return tuple(i.scale for i in self.inputs) + tuple(s.scale for s in ax.derived)

    def residual_scales(self):
        return tuple(s.scale for s in self.axes[0].residuals)

    def codes(self, inputs_si):
        """Integer codes ``round(x / lsb)`` (int64, NaN -> an invalid code) of
        ``(n, n_raw_total)`` SI readings in ``design.raw_inputs`` order."""
        x = np.asarray(inputs_si, float)
        lsb = np.tile([i.lsb for i in self.inputs], len(self.axes))
        with np.errstate(invalid="ignore"):
            q = np.rint(x / lsb)
        bad = ~np.isfinite(q)
        q = np.clip(np.where(bad, 0, q), -2.0**31, Q31_MAX)
        q = q.astype(np.int64)
        if bad.any():
            hi = np.tile([max(i.hi_code) for i in self.inputs], len(self.axes))
            q = np.where(bad, np.broadcast_to(hi + 1, q.shape), q)
        return q

    def dequantised(self, codes):
        """SI values ``code * lsb`` of integer codes."""
        lsb = np.tile([i.lsb for i in self.inputs], len(self.axes))
        return np.asarray(codes, float) * lsb


# --- filter figures --------------------------------------------------------------

def _den(a):
    return np.array([1.0, -float(a[0]), -float(a[1])])


def _radius(a):
    r = np.roots(_den(a)) if any(a) else np.array([])
    return float(np.max(np.abs(r))) if r.size else 0.0


def _length(a):
    """Samples until an impulse response of poles of radius ``r`` decays by 1e-17."""
    r = _radius(a)
    return 3 if r == 0 else int(min(2_000_000, math.ceil(math.log(1e-17) / math.log(r)) + 8))


def impulse(b, a, n=None):
    """Impulse response of ``(b0 + b1 z^-1 + b2 z^-2) / (1 - a1 z^-1 - a2 z^-2)``."""
    n = n or _length(a)
    x = np.zeros(n)
    x[0] = 1.0
    return lfilter(np.asarray(b, float), _den(a), x)


def l1_norm(b, a):
    """``sum_n |h[n]|``: the worst-case gain from a bounded input to the output."""
    return float(np.abs(impulse(b, a)).sum())


def _fit_frac(bound_units, headroom):
    """Largest f with ``bound_units * 2^f * 2^headroom <= 2^31 - 1``."""
    if bound_units <= 0:
        return 30
    return int(math.floor(math.log2(Q31_MAX / (bound_units * 2**headroom))))


def _quantise(coefs):
    """Post-shift ``p`` and Q31 mantissas ``round(c 2^(31-p))`` of real coefficients:
    the smallest ``p`` with every ``|m| <= 2^31 - 1`` and ``sum |m| < 2^32 - 1``,
    so that ``sum |m| 2^31 + R < 2^63``: the 64-bit accumulator cannot overflow
    for any int32 inputs and states (also when they saturate)."""
    p = 0
    while True:
        m = [int(round(c * 2.0 ** (31 - p))) for c in coefs]
        if max(abs(v) for v in m) <= Q31_MAX and sum(abs(v) for v in m) < 2**32 - 1:
            break
        p += 1
    if p > 30:
        raise FixedPointError(f"coefficients up to {max(abs(c) for c in coefs):.3g} need a post-shift above 30")
    return p, m


def _section(name, kind, sec, in_scales, in_bounds, in_int_bounds, unit, settings, dtype_frac=None,
             kernel=None):
    """Scale, quantise and check one section; ``unit``: SI of the output's 2^0;
    ``dtype_frac``/``kernel``: the output format and kernel shared by all axes."""
    b = np.array(sec.b, float)
    a = np.array(sec.a, float)
    bound = sum(l1_norm(b[k], a) * in_bounds[k] for k in range(len(in_bounds)))
    frac = _fit_frac(bound / unit, settings.headroom_bits) if dtype_frac is None else dtype_frac
    scale = unit * 2.0**-frac
    c_b = [[v * in_scales[k] / scale for v in b[k]] for k in range(len(b))]
    p, m = _quantise([v for row in c_b for v in row] + list(a))
    mb = tuple(tuple(m[3 * k:3 * k + 3]) for k in range(len(b)))
    ma = tuple(m[-2:])
    q = 2.0 ** (31 - p)
    rel = [abs(mv / q - cv) / abs(cv) for mv, cv in zip(m, [v for row in c_b for v in row] + list(a)) if cv != 0]
    aq = np.array(ma, float) / q
    dc = 0.0
    for k in range(len(b)):
        g = b[k].sum() / _den(a).sum()
        gq = (np.array(mb[k], float) / q * scale / in_scales[k]).sum() / _den(aq).sum()
        if g != 0:
            dc = max(dc, abs(gq - g) / abs(g))
    r, rq = _radius(a), _radius(aq)
    if any(a) and (rq >= 1 or (1 - rq) < (1 - settings.pole_margin) * (1 - r)):
        raise FixedPointError(f"{name}: quantised poles at |z| = {rq:.9f} (design {r:.9f}) "
                              f"leave less than {1 - settings.pole_margin:g} of the margin to the unit circle")
    p_design = np.sort_complex(np.roots(_den(a))) if any(a) else np.array([])
    p_quant = np.sort_complex(np.roots(_den(aq))) if any(a) else np.array([])
    pole_dz = float(np.max(np.abs(p_design - p_quant))) if p_design.size else 0.0
    g = impulse([1.0, 0.0, 0.0], a)
    gain1 = float(np.abs(g).sum())
    kernel = kernel or ("32x64" if gain1 > settings.extended_noise_gain else "q31")
    lsb_noise = scale / math.sqrt(12)
    noise = lsb_noise * (1.0 if kernel == "32x64" else float(np.sqrt((g * g).sum())))
    out_int = min(Q31_MAX, math.ceil(bound / scale) + 1)
    acc = sum(abs(mv) * in_int_bounds[k] for k in range(len(b)) for mv in mb[k]) + sum(abs(v) * out_int for v in ma)
    return QSection(name, kind, tuple(sec.inputs), mb, ma, p, kernel, scale, frac, bound, int(acc),
                    max(rel, default=0.0), dc, r, pole_dz, gain1, noise)


def q31_map(name, m, in_scale, in_bound, unit, settings, frac=None, scales=None):
    """Q31 realisation of an input map ``m`` (:class:`~codegen.discrete.signal_chain.InputMap`)
    of a reading stored with scale ``in_scale`` (SI per integer; the partner
    has the same format). With ``X = 2^31 in_scale`` the reading's full scale
    and ``mul(a, b) = floor(a b / 2^31)``, a monomial ``M = X_p O_q`` built by
    ``mul`` as the float one (signal_chain.power_product) stands for
    ``x^p o^q = X^(p+q) M / 2^31``; its coefficient in output integers is
    ``k = c X^(p+q) / (2^31 scale_y)``, quantised with one post-shift ``p`` for
    all terms (mantissas in ``b`` then ``a``, zero padded to five)::

        y = sat32((x >> map_shift) + sum_k floor(m_k M_k / 2^(31 - p)))

    ``scale_y = unit 2^-f``, ``f`` fitted to the bound ``|x| + sum |c| |x|^p |o|^q``.
    The partner readings (``scales``: SI per stored integer of each raw reading)
    enter the reading's format as ``sat32(floor(m_j x_j / 2^(31 - p_j)))``,
    ``m_j 2^(p_j - 31) = gain_j scale_j / in_scale`` (``partner_q``)."""
    bound = in_bound + sum(abs(c) * in_bound ** (p + q) for c, p, q in m.terms)
    frac = _fit_frac(bound / unit, settings.headroom_bits) if frac is None else frac
    scale = unit * 2.0 ** -frac
    shift = int(round(math.log2(scale / in_scale)))
    if shift < 0 or abs(scale / in_scale - 2.0 ** shift) > 1e-12 * 2.0 ** shift:
        raise FixedPointError(f"{name}: the map's format (2^{frac} per {unit:g}) is finer than its reading's")
    full = Q31_MAX * in_scale
    ks = [c * full ** (p + q) / (2.0 ** 31 * scale) for c, p, q in m.terms]
    post, mant = _quantise(ks)
    mant = mant + [0] * (5 - len(mant))
    err = max((abs(v / 2.0 ** (31 - post) - k) / abs(k) for v, k in zip(mant, ks) if k), default=0.0)
    partner_q = []
    for reading, gain in m.partner if m.cross else ():
        p_j, (m_j,) = _quantise([gain * scales[reading] / in_scale])
        partner_q.append((m_j, p_j))
    return QSection(name, "map", (m.reading,), (tuple(mant[:3]),), tuple(mant[3:]), post, "q31", scale, frac,
                    bound, 0, err, 0.0, 0.0, 0.0, 0.0, scale / math.sqrt(12), map_shift=shift,
                    partner_q=tuple(partner_q))


def design_fixed(design, config):
    """Q31 formats and mantissas of ``design`` under ``config``'s ``[fixedpoint]``."""
    settings = config.required("fixedpoint")
    ax0 = design.axes[0]
    missing = [n for n in ax0.chain.raw_inputs if n not in settings.lsb]
    if missing:
        raise ConfigError(f"{config.path} [fixedpoint.inputs]: no LSB for raw inputs {missing}")
    inputs = []
    for j, name in enumerate(ax0.chain.raw_inputs):
        lsb = settings.lsb[name]
        lo = tuple(int(math.ceil(ax.input_range[j][0] / lsb - 1e-9)) for ax in design.axes)
        hi = tuple(int(math.floor(ax.input_range[j][1] / lsb + 1e-9)) for ax in design.axes)
        big = max(max(abs(v) for v in lo), max(abs(v) for v in hi))
        shift = max(0, _fit_frac(big, 0))
        inputs.append(InputFormat(name, lsb, shift, lo, hi))
    # formats shared by all axes: the smallest f over the axes
    fracs, kernels = {}, {}
    for ax in design.axes:
        for q in _axis_sections(design, ax, inputs, settings, {}, {}):
            fracs[q.name] = min(fracs.get(q.name, 99), q.frac)
            if kernels.get(q.name) != "32x64":
                kernels[q.name] = q.kernel
    axes = tuple(_axis(design, ax, inputs, settings, fracs, kernels) for ax in design.axes)
    return FixedDesign(design, settings, tuple(inputs), axes)


def _axis_sections(design, ax, inputs, settings, fracs, kernels):
    chain = ax.chain
    scale, bound, ibound, unit = {}, {}, {}, {}
    for i in inputs:
        scale[i.name] = i.scale
        bound[i.name] = max(max(abs(v) for v in i.lo_code), max(abs(v) for v in i.hi_code)) * i.lsb
        ibound[i.name] = min(Q31_MAX, int(round(bound[i.name] / i.scale)))
        unit[i.name] = i.lsb
    out = []
    for d in chain.derived:
        src = d.source
        if d.role == "map":
            q = q31_map(d.name, d.section, scale[src], bound[src], unit[src], settings, fracs.get(d.name), scale)
        else:
            q = _section(d.name, "derived", d.section, [scale[src]], [bound[src]], [ibound[src]], unit[src],
                         settings, fracs.get(d.name), kernels.get(d.name))
        scale[d.name], bound[d.name], unit[d.name] = q.scale, q.bound, unit[src]
        ibound[d.name] = Q31_MAX
        out.append(q)
    for b in ax.banks:
        for sec in b.sections:
            route = chain.routes[sec.name]
            out.append(_section(sec.name, "residual", sec, [scale[s] for s in route], [bound[s] for s in route],
                                [ibound[s] for s in route], 1.0, settings, fracs.get(sec.name),
                                kernels.get(sec.name)))
    return out


@dataclass(frozen=True)
class _OnePole:
    """An adaptive threshold's low-pass as a section of one or two inputs:
    ``u = b |s| (+ b_r |s' - s'_z1|) + a u[n-1]``."""

    inputs: tuple
    b: tuple
    a: tuple


#: largest relative error of an adaptive threshold's quantised coefficients
ADAPTIVE_COEF_ERROR = 1e-3


def _signal_format(ax, secs, inputs, name):
    """``(scale, bound, integer bound)`` of chain signal ``name`` in q31."""
    derived = {q.name: q for q in secs}
    if name in derived:
        return derived[name].scale, derived[name].bound, Q31_MAX
    fmt = next(i for i in inputs if i.name == name)
    bound = max(max(abs(v) for v in fmt.lo_code), max(abs(v) for v in fmt.hi_code)) * fmt.lsb
    return fmt.scale, bound, min(Q31_MAX, int(round(bound / fmt.scale)))


def _adaptive(design, ax, secs, inputs, lim, res, settings):
    """The q31 section of ``lim.adaptive`` of residual section ``res``: input
    ``|s|`` in the signal's format (bound ``max|s|``) and, with a rate term,
    ``min(|s' - s'_z1|, 2^31 - 1)`` in ``s'``'s format; output in the
    residual's format (an increment beyond int32 saturates: the threshold is
    then at the rail). Always the q31 kernel: its own rounding, amplified by
    ``||1/A||_1 = 1/(1 - p)`` (16 at 10 Hz), stays a few LSBs of the
    residual's format, far below any floor, and it costs a third of the 32x64 one."""
    ad = lim.adaptive
    fmts = [_signal_format(ax, secs, inputs, ad.signal)]
    b, a = ad.coefficients(design.sample_time)
    rows = [(b, 0.0, 0.0)]
    if ad.rate_signal is not None:
        scale, bound, ibound = _signal_format(ax, secs, inputs, ad.rate_signal)
        step = min(2 * ibound, Q31_MAX)  # the C clamps |s' - s'_z1| to int32
        fmts.append((scale, step * scale, step))
        rows.append((ad.rate_coefficient(design.sample_time), 0.0, 0.0))
    q = _section(f"{res.name}.adaptive", "adaptive", _OnePole(ad.signals, tuple(rows), (a, 0.0)),
                 [f[0] for f in fmts], [f[1] for f in fmts], [f[2] for f in fmts], 1.0, settings, res.frac, "q31")
    if q.coef_error > ADAPTIVE_COEF_ERROR:
        raise FixedPointError(f"{ax.name}.{res.name}: the adaptive threshold's coefficients lose "
                              f"{q.coef_error:.2g} (relative) in q31 (gain {ad.gain:g} on {ad.signal}"
                              + (f", rate gain {ad.rate_gain:g} on {ad.rate_signal}" if ad.rate_signal else "")
                              + f"); limit {ADAPTIVE_COEF_ERROR:g}")
    return q


@dataclass(frozen=True)
class QShare:
    """A shared adaptive term in q31: ``t = sat32(t_i + ((m u_j + R) >> (31 - postshift)))``,
    ``u_j`` the int32 term of residual ``share`` (axis index), ``m 2^(postshift - 31)``
    = ``scale`` times the ratio of the two residuals' formats."""

    share: int
    mantissa: int
    postshift: int
    coef_error: float


def _shared(ax, lim, res, shared_res, index):
    """The :class:`QShare` of ``lim.adaptive`` (a SharedAdaptive) of residual
    section ``res``; ``shared_res``: the shared residual's section."""
    k = lim.adaptive.scale * shared_res.scale / res.scale
    p, (m,) = _quantise([k])
    err = abs(m * 2.0 ** (p - 31) - k) / k
    if err > ADAPTIVE_COEF_ERROR:
        raise FixedPointError(f"{ax.name}.{res.name}: the shared adaptive scale loses {err:.2g} (relative) in "
                              f"q31; limit {ADAPTIVE_COEF_ERROR:g}")
    return QShare(index, m, p, err)


def _axis(design, ax, inputs, settings, fracs, kernels):
    secs = _axis_sections(design, ax, inputs, settings, fracs, kernels)
    nd = len(ax.chain.derived)
    res = tuple(secs[nd:])
    lims = [lim for b in ax.banks for lim in b.limits]
    thr = tuple(int(math.floor(lim.threshold / q.scale)) for lim, q in zip(lims, res))
    small = [q.name for q, t in zip(res, thr) if t < 1]
    if small:
        raise FixedPointError(f"axis {ax.name}: thresholds of {small} are below one LSB of their Q31 format "
                              "(the input ranges are too wide for them: narrow [fdi.input_range])")
    names = [q.name for q in res]
    adaptive = tuple(None if lim.adaptive is None else
                     _shared(ax, lim, q, res[names.index(lim.adaptive.share)], names.index(lim.adaptive.share))
                     if isinstance(lim.adaptive, SharedAdaptive) else
                     _adaptive(design, ax, secs[:nd], inputs, lim, q, settings)
                     for lim, q in zip(lims, res))
    levels = tuple(None if lim.noise is None else noise_level(lim.noise.level, q.scale) for lim, q in zip(lims, res))
    small = [q.name for q, v in zip(res, levels) if v is not None and v < 1]
    big = [q.name for q, v in zip(res, levels) if v is not None and v * NOISE_CLIP >= 2**64]
    if big:
        raise FixedPointError(f"axis {ax.name}: the noise levels of {big} exceed the 64-bit statistic "
                              f"({NOISE_CLIP} w^2 must stay below 2^64 in the residual's integer units)")
    if small:
        raise FixedPointError(f"axis {ax.name}: the noise levels of {small} are below one LSB of their Q31 format "
                              "(narrow [fdi.input_range] or raise [fdi.residuals.*.noise].level)")
    trim = tuple(0 if lim.trim is None else min(int(math.floor(lim.trim.limit / q.scale)), Q31_MAX)
                 for lim, q in zip(lims, res))
    small = [q.name for q, lim, t in zip(res, lims, trim) if lim.trim is not None and t < 1]
    if small:
        raise FixedPointError(f"axis {ax.name}: start-up trim limits of {small} are below one LSB of their Q31 "
                              "format (raise [fdi.residuals.<name>].trim.limit)")
    return FixedAxis(ax.name, tuple(secs[:nd]), res, thr, adaptive, noise_levels=levels, trim_limits=trim)


def observed_headroom(fixed, runs):
    """Largest observed |value| / worst-case bound per ``axis.section`` over
    ``runs`` (list of :class:`~sim_harness.verify.fixed_reference.FixedRun`)."""
    out = {}
    nsig = len(fixed.design.axes[0].chain.signals)
    nraw = len(fixed.inputs)
    nres = len(fixed.axes[0].residuals)
    for run in runs:
        for k, ax in enumerate(fixed.axes):
            for j, q in enumerate(ax.derived):
                v = np.abs(run.signals[:, k * nsig + nraw + j].astype(float)).max() * q.scale
                out[f"{ax.name}.{q.name}"] = max(out.get(f"{ax.name}.{q.name}", 0.0), v / q.bound)
            for j, q in enumerate(ax.residuals):
                v = np.abs(run.residuals[:, k * nres + j].astype(float)).max() * q.scale
                out[f"{ax.name}.{q.name}"] = max(out.get(f"{ax.name}.{q.name}", 0.0), v / q.bound)
    return out


def section_table(fixed):
    """Rows (dicts of strings) for the report and the CLI summary, one per section and axis."""
    rows = []
    for ax in fixed.axes:
        thr = dict(zip([q.name for q in ax.residuals], ax.thresholds))
        for q in ax.derived + ax.residuals:
            noise = f"{q.noise_rms:.2g}"
            if q.kind == "residual":
                noise += f" ({100 * q.noise_rms / (thr[q.name] * q.scale):.2g} % thr)"
            rows.append({"name": f"{ax.name}.{q.name}", "kind": q.kind, "q": f"f={q.frac}",
                         "scale": f"{q.scale:.4g}", "postshift": q.postshift, "kernel": q.kernel,
                         "radius": f"{q.pole_radius:.5f}", "gain": f"{q.noise_gain_l1:.3g}",
                         "headroom": f"{q.headroom_db:.1f}", "coef": f"{q.coef_error:.2g}",
                         "dc": f"{q.dc_error:.2g}", "pole_dz": f"{q.pole_dz:.2g}", "noise": noise,
                         "bound": f"{q.bound:.4g}"})
    return rows
