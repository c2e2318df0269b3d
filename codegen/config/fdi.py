"""``[fdi]``: how the residuals are discretised and evaluated.

Discretisation (``discretization = {method, prewarp_hz}``), analog
prefilters, the warm-up/inhibit window (samples), each raw input's validity
range (SI), each residual's threshold (residual units) and persistence
(samples) with an optional adaptive term, the isolation hold, the sensor
dynamics the residuals are aligned to, the input maps (a polynomial
correction of a reading in it and the other axis's same reading), and the
on-target update's parameter ranges. What they mean: :mod:`codegen.discrete.evaluation`, docs/codegen.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from codegen.config.axes import AXIS_PARAMETERS
from codegen.config.values import (FLOAT32_MAX, ConfigError, below_nyquist, count, finite_number, finite_positive,
                                   known_keys)

#: discretisation methods of the residual filters (codegen.discrete.discretize)
DISCRETIZATION_METHODS = ("tustin", "zoh")
#: largest persistence, inhibit and hold count (the C keeps them in uint16)
MAX_PERSISTENCE = 65535
#: the keys of ``[fdi]``
FDI_KEYS = ("analog_inputs", "align_prefilters", "discretization", "inhibit_samples", "isolation_hold_samples",
            "input_range", "residuals", "update_limits", "sensor_dynamics", "quiet_fraction",
            "input_maps")
#: most terms of one input map (they fit a derived signal's five coefficient slots)
MAX_MAP_TERMS = 5
#: highest power of a reading in an input map term
MAX_MAP_POWER = 3


@dataclass(frozen=True)
class AdaptiveThreshold:
    """``t_n = threshold + m_n``, ``m_n`` the one-pole low-pass (``lowpass_hz``,
    Hz, DC gain 1) of ``gain |s_n| + rate_gain |s'_n - s'_(n-1)| / T``: ``s``
    (``signal``) and ``s'`` (``rate_signal``, optional) chain signals of the
    same axis, ``T`` the sample time. ``gain`` in residual units per signal
    unit, ``rate_gain`` per signal unit per second (SI): a model error that
    follows the signal (a gain spread) and one that follows its rate (a
    sensor-lag spread, ``dlag * ds/dt``)."""

    signal: str
    gain: float
    lowpass_hz: float
    rate_signal: str | None = None
    rate_gain: float = 0.0

    @property
    def signals(self):
        """The chain signals the threshold reads: ``(signal,)`` or ``(signal, rate_signal)``."""
        return (self.signal,) if self.rate_signal is None else (self.signal, self.rate_signal)

    def pole(self, sample_time):
        """``p = exp(-2 pi f_c T)`` (float64)."""
        return math.exp(-2.0 * math.pi * self.lowpass_hz * float(sample_time))

    def coefficients(self, sample_time):
        """``(b, a) = (g (1 - p), p)`` of ``m_n = b |s_n| + b_r |ds'_n| + a m_{n-1}`` (float64)."""
        p = self.pole(sample_time)
        return self.gain * (1.0 - p), p

    def rate_coefficient(self, sample_time):
        """``b_r = rate_gain (1 - p) / T`` (float64; 0 without a rate term)."""
        return self.rate_gain * (1.0 - self.pole(sample_time)) / float(sample_time)

    def as_dict(self):
        out = {"signal": self.signal, "gain": self.gain, "lowpass_hz": self.lowpass_hz}
        if self.rate_signal is not None:
            out.update(rate_signal=self.rate_signal, rate_gain=self.rate_gain)
        return out


@dataclass(frozen=True)
class SharedAdaptive:
    """``t_n = threshold + scale * m_n``, ``m_n`` the adaptive term of residual
    ``share`` (an :class:`AdaptiveThreshold` of the same bank): two residuals
    that see the same motion-dependent model error (a gain or lag spread of
    a sensor both read) share one filter; ``scale`` (> 0) converts it to this
    residual's units and size."""

    share: str
    scale: float

    def as_dict(self):
        return {"share": self.share, "scale": self.scale}


#: ratios a fast count may take: powers of two keep ``ratio * t`` exact in float32 and q31
FAST_RATIOS = (2, 4, 8, 16)


@dataclass(frozen=True)
class FastCount:
    """A sample with ``|r| > ratio * t`` advances the persistence counter by
    ``step`` instead of 1: a large fault reaches the persistence ``N`` in
    ``ceil(N / step)`` samples while a residual hovering near ``t`` still
    needs ``N`` net samples (``ratio`` in :data:`FAST_RATIOS`, ``2 <= step <= N``)."""

    ratio: int
    step: int

    def as_dict(self):
        return {"ratio": self.ratio, "step": self.step}


#: window lengths (samples) a noise test may take: a power of two is an exact
#: weight 2^-k in float32 and a shift in q31
NOISE_WINDOWS = tuple(2**k for k in range(1, 16))


@dataclass(frozen=True)
class NoiseTest:
    """A variance test for noise faults: the exponentially weighted mean
    square of the residual's sample-to-sample change, over about ``window``
    samples (a power of two, :data:`NOISE_WINDOWS`)::

        v_n = v_{n-1} + (min((r_n - r_{n-1})^2, 16 level^2) - v_{n-1}) / W,   v = 0 at init

    counts a sample as over the threshold while ``v_n > level^2``;
    ``level`` is the rms change (residual units per sample); the exact
    arithmetic is :func:`codegen.discrete.evaluation.noise_statistic`'s."""

    level: float
    window: int

    @property
    def shift(self):
        """``k`` with ``window = 2^k``."""
        return self.window.bit_length() - 1

    def as_dict(self):
        return {"level": self.level, "window": self.window}


#: largest start-up trim window (samples): a power of two the C counts in uint16
MAX_TRIM_SAMPLES = 32768


@dataclass(frozen=True)
class StartupTrim:
    """Start-up offset trim: once the init inhibit ends, ``samples`` (``M``, a
    power of two: the mean is an exact scaling in float32 and a shift in q31)
    more samples of the raw residual are summed with the residual inhibited;
    then ``offset = clamp(sum / M, -limit, +limit)`` (``limit`` in residual
    units) and the residual is ``r - offset`` from then on
    (:mod:`codegen.discrete.evaluation`)."""

    samples: int
    limit: float

    @property
    def shift(self):
        """``log2 M``."""
        return self.samples.bit_length() - 1

    def as_dict(self):
        return {"samples": self.samples, "limit": self.limit}


@dataclass(frozen=True)
class ResidualLimits:
    """Threshold (residual units) and persistence (samples) of one residual;
    ``adaptive``: an :class:`AdaptiveThreshold` (or a :class:`SharedAdaptive`)
    added to the threshold, or None;
    ``fast``: a :class:`FastCount`, or None (every sample over ``t`` counts 1);
    ``noise``: a :class:`NoiseTest`, or None (no variance test);
    ``trim``: a :class:`StartupTrim`, or None (no offset removed)."""

    threshold: float
    persistence: int
    adaptive: AdaptiveThreshold | SharedAdaptive | None = None
    fast: FastCount | None = None
    noise: NoiseTest | None = None
    trim: StartupTrim | None = None

    def as_list(self):
        """``[threshold, persistence]`` (+ the adaptive table, + ``{"fast": ...}``,
        + ``{"noise": ...}``, + ``{"trim": ...}``, when set): the digest's view."""
        out = [self.threshold, self.persistence]
        if self.adaptive is not None:
            out.append(self.adaptive.as_dict())
        if self.fast is not None:
            out.append({"fast": self.fast.as_dict()})
        if self.noise is not None:
            out.append({"noise": self.noise.as_dict()})
        if self.trim is not None:
            out.append({"trim": self.trim.as_dict()})
        return out


@dataclass(frozen=True)
class FDISettings:
    """The ``[fdi]`` table: code generation and residual evaluation settings."""

    analog_inputs: tuple
    align_prefilters: bool
    method: str
    prewarp_hz: float
    inhibit_samples: int | None  # None: not configured (tvcfdi generate derives it)
    input_range: dict  # raw input -> (lo, hi), SI
    residuals: dict  # residual name -> ResidualLimits
    isolation_hold: int = 0  # samples a fired pattern must hold before "isolated" (0: at once)
    # parameter -> relative half-range r of a parameter record: design x (1 +- r)
    update_limits: dict = field(default_factory=dict)
    # raw reading -> (lag s, delay s) of a sensor that lags (signal_chain: sensor dynamics)
    sensor_dynamics: dict = field(default_factory=dict)
    # q of the quiet test: "isolated" also needs every residual outside may_k quiet (0: no test)
    quiet_fraction: float = 0.0
    # raw reading -> {"terms": {axis: ((coef, p, q), ...)}, "partner": {axis: ((reading, gain), ...)}}:
    # reading + sum coef x^p o^q, o from the other axis's readings (signal_chain: input maps)
    input_maps: dict = field(default_factory=dict)

    @property
    def settle_samples(self):
        """Samples after init before every residual is evaluated: the inhibit
        window plus the longest start-up trim window (without invalid inputs)."""
        trims = [lim.trim.samples for lim in self.residuals.values() if lim.trim is not None]
        return (self.inhibit_samples or 0) + max(trims, default=0)

    def as_dict(self):
        out = {"analog_inputs": list(self.analog_inputs), "align_prefilters": self.align_prefilters,
               "method": self.method, "prewarp_hz": self.prewarp_hz,
               "inhibit_samples": self.inhibit_samples,
               "input_range": {k: list(v) for k, v in self.input_range.items()},
               "residuals": {k: v.as_list() for k, v in self.residuals.items()},
               "update_limits": dict(self.update_limits)}
        if self.isolation_hold:
            out["isolation_hold_samples"] = self.isolation_hold
        if self.sensor_dynamics:
            out["sensor_dynamics"] = {k: list(v) for k, v in self.sensor_dynamics.items()}
        if self.quiet_fraction:
            out["quiet_fraction"] = self.quiet_fraction
        if self.input_maps:
            out["input_maps"] = {k: _map_dict(v) for k, v in self.input_maps.items()}
        return out


def _map_dict(spec):
    """An input map as the design description holds it (plain lists)."""
    out = {"partner": {a: [list(g) for g in gains] for a, gains in spec["partner"].items()}}
    if spec.get("derive"):
        name, geometry = spec["derive"]
        out["derive"] = {"name": name, "geometry": dict(geometry)}
    else:
        out["terms"] = {a: [list(t) for t in terms] for a, terms in spec["terms"].items()}
    return out


def parse_fdi(fdi, where, rate_hz=None, inhibit_required=True):
    """The :class:`FDISettings` of an ``[fdi]`` table (``where``: "file [fdi]").

    ``rate_hz``: the firmware rate the frequencies are checked against
    (:func:`check_rate`); None when it is derived later. ``inhibit_samples``
    may be left out only when not ``inhibit_required``."""
    if not isinstance(fdi, dict):
        raise ConfigError(f"{where}: expected a table")
    known_keys(fdi, FDI_KEYS, where)
    analog = fdi.get("analog_inputs", [])
    if not isinstance(analog, list) or not all(isinstance(a, str) for a in analog):
        raise ConfigError(f"{where}.analog_inputs: expected a list of signal names")
    disc = fdi.get("discretization", {})
    if not isinstance(disc, dict):
        raise ConfigError(f"{where}.discretization: expected a table {{ method, prewarp_hz }}")
    known_keys(disc, ("method", "prewarp_hz"), f"{where}.discretization")
    method = disc.get("method", "tustin")
    if method not in DISCRETIZATION_METHODS:
        raise ConfigError(f"{where}.discretization.method: {method!r}; choose one of {list(DISCRETIZATION_METHODS)}")
    prewarp = finite_number(disc.get("prewarp_hz", 0.0), f"{where}.discretization.prewarp_hz")
    if prewarp < 0:
        raise ConfigError(f"{where}.discretization.prewarp_hz: {prewarp} must be 0 (none) or positive")
    align = fdi.get("align_prefilters", True)
    if not isinstance(align, bool):
        raise ConfigError(f"{where}.align_prefilters: {align!r} is not true/false")
    inhibit = fdi.get("inhibit_samples")
    if inhibit is not None or inhibit_required:
        inhibit = count(inhibit, f"{where}.inhibit_samples", 1, MAX_PERSISTENCE)
    hold = count(fdi.get("isolation_hold_samples", 0), f"{where}.isolation_hold_samples", 0, MAX_PERSISTENCE)
    quiet = finite_number(fdi.get("quiet_fraction", 0.0), f"{where}.quiet_fraction")
    if not 0 <= quiet < 1:
        raise ConfigError(f"{where}.quiet_fraction: {quiet} must be in [0, 1) (0: no quiet test; "
                          "0.5: quiet below half the threshold)")
    settings = FDISettings(tuple(analog), align, method, prewarp, inhibit,
                           _input_ranges(fdi.get("input_range") or {}, f"{where}.input_range"),
                           _residuals(fdi.get("residuals") or {}, f"{where}.residuals"), hold,
                           _update_limits(fdi.get("update_limits", {}), f"{where}.update_limits"),
                           _sensor_dynamics(fdi.get("sensor_dynamics", {}), f"{where}.sensor_dynamics"), quiet,
                           _input_maps(fdi.get("input_maps", {}), f"{where}.input_maps"))
    if rate_hz is not None:
        check_rate(settings, rate_hz, where)
    return settings


def check_rate(settings, rate_hz, where):
    """The frequencies of ``settings`` below the Nyquist frequency of ``rate_hz``
    (Hz) and every sensor delay at least one sample."""
    if settings.prewarp_hz:
        below_nyquist(settings.prewarp_hz, rate_hz, f"{where}.discretization.prewarp_hz")
    for name, lim in settings.residuals.items():
        if isinstance(lim.adaptive, AdaptiveThreshold):
            below_nyquist(lim.adaptive.lowpass_hz, rate_hz, f"{where}.residuals.{name}.adaptive.lowpass_hz")
    for name, (_, delay) in settings.sensor_dynamics.items():
        if delay and delay < 1.0 / rate_hz:
            raise ConfigError(f"{where}.sensor_dynamics.{name}.delay_s: {delay} s is below one sample "
                              f"({1.0 / rate_hz} s)")


def _table_of(tab, where, what):
    if not isinstance(tab, dict):
        raise ConfigError(f"{where}: expected a table of {what}")
    return tab


def _input_ranges(tab, where):
    """``{raw input: (lo, hi)}`` (SI), ``lo < hi``."""
    ranges = {}
    for name, val in _table_of(tab, where, "readings to [low, high]").items():
        loc = f"{where}.{name}"
        if not (isinstance(val, list) and len(val) == 2):
            raise ConfigError(f"{loc}: expected [low, high]")
        lo, hi = (finite_number(v, loc) for v in val)
        if not lo < hi:
            raise ConfigError(f"{loc}: low {lo} is not below high {hi}")
        ranges[name] = (lo, hi)
    return ranges


def _residuals(tab, where):
    """``{residual: ResidualLimits}``: threshold > 0 (float32), persistence >= 1."""
    residuals = {}
    for name, lim in _table_of(tab, where, "residuals to { threshold, persistence }").items():
        loc = f"{where}.{name}"
        if not isinstance(lim, dict):
            raise ConfigError(f"{loc}: expected a table with threshold and persistence")
        if "threshold" not in lim or "persistence" not in lim:
            raise ConfigError(f"{loc}: needs both 'threshold' and 'persistence'")
        known_keys(lim, ("threshold", "persistence", "adaptive", "fast", "noise", "trim"), loc)
        persistence = count(lim["persistence"], f"{loc}.persistence", 1, MAX_PERSISTENCE)
        residuals[name] = ResidualLimits(finite_number(lim["threshold"], f"{loc}.threshold", True, (0, FLOAT32_MAX)),
                                         persistence, _adaptive(lim.get("adaptive"), f"{loc}.adaptive"),
                                         _fast(lim.get("fast"), f"{loc}.fast", persistence),
                                         _noise(lim.get("noise"), f"{loc}.noise"),
                                         _trim(lim.get("trim"), f"{loc}.trim"))
    return residuals


def _pair(tab, keys, example, where):
    """``tab`` is a table of exactly the two ``keys`` (ConfigError naming ``where`` otherwise)."""
    if not isinstance(tab, dict):
        raise ConfigError(f"{where}: expected a table {{ {example} }}")
    known_keys(tab, keys, where)
    if set(tab) != set(keys):
        raise ConfigError(f"{where}: needs both '{keys[0]}' and '{keys[1]}'")


def _noise(tab, where):
    """``noise = {level, window}`` of a residual (None when absent)."""
    if tab is None:
        return None
    _pair(tab, ("level", "window"), "level = rms change per sample, window = 1024", where)
    window = tab["window"]
    if isinstance(window, bool) or window not in NOISE_WINDOWS:
        raise ConfigError(f"{where}.window: {window!r} must be a power of two from {NOISE_WINDOWS[0]} to "
                          f"{NOISE_WINDOWS[-1]} samples (an exact weight 2^-k in float32, a shift in q31)")
    # level^2 stays a normal float32 (> 2^-126) and below its maximum
    level = finite_number(tab["level"], f"{where}.level", True, (1e-18, 1e18))
    return NoiseTest(level, int(window))


def _trim(tab, where):
    """``trim = {samples, limit}`` of a residual (None when absent): ``samples`` a
    power of two in [2, :data:`MAX_TRIM_SAMPLES`], ``limit`` > 0 (residual units,
    float32)."""
    if tab is None:
        return None
    _pair(tab, ("samples", "limit"), "samples = 256, limit = L", where)
    m = count(tab["samples"], f"{where}.samples", 2, MAX_TRIM_SAMPLES)
    if m & (m - 1):
        raise ConfigError(f"{where}.samples: {m} is not a power of two (the mean sum / samples must be an "
                          "exact scaling in float32 and a shift in q31)")
    return StartupTrim(m, finite_number(tab["limit"], f"{where}.limit", True, (0, FLOAT32_MAX)))


def _fast(tab, where, persistence):
    """``fast = {ratio, step}`` of a residual (None when absent)."""
    if tab is None:
        return None
    _pair(tab, ("ratio", "step"), "ratio = 2, step = 3", where)
    ratio = tab["ratio"]
    if isinstance(ratio, bool) or ratio not in FAST_RATIOS:
        raise ConfigError(f"{where}.ratio: {ratio!r} must be one of {list(FAST_RATIOS)} (a power of two keeps "
                          "ratio x threshold exact in float32 and q31)")
    if persistence < 2:
        raise ConfigError(f"{where}: a persistence of {persistence} fires at the first sample already")
    return FastCount(int(ratio), count(tab["step"], f"{where}.step", 2, persistence))


def _sensor_dynamics(tab, where):
    """``{reading: (lag s, delay s)}`` of ``[fdi.sensor_dynamics]``: each lag and
    delay >= 0 and below 1 s, not both 0."""
    out = {}
    for name, val in _table_of(tab, where, "readings to { lag_s, delay_s }").items():
        loc = f"{where}.{name}"
        if not isinstance(val, dict) or set(val) - {"lag_s", "delay_s"}:
            raise ConfigError(f"{loc}: expected {{ lag_s = ..., delay_s = ... }} (seconds)")
        lag, delay = (finite_number(val.get(k, 0.0), f"{loc}.{k}") for k in ("lag_s", "delay_s"))
        if not (0 <= lag < 1 and 0 <= delay < 1) or lag == delay == 0:
            raise ConfigError(f"{loc}: lag_s {lag} and delay_s {delay} must be in [0, 1) s, not both 0")
        out[name] = (lag, delay)
    return out


def _input_maps(tab, where):
    """``{reading: {"terms": {axis: ((coef, p, q), ...)} or None, "derive": (name, geometry) or None,
    "partner": {axis: ((reading, gain), ...)}}}`` of ``[fdi.input_maps]``: the
    reading ``x`` becomes ``x + sum coef x^p o^q``.

    The terms are either given per axis (``<axis> = [[coef, p, q], ...]``, at
    most MAX_MAP_TERMS, ``p, q`` integers in 0..MAX_MAP_POWER with ``1 <= p + q
    <= MAX_MAP_POWER``, each ``(p, q)`` once; ``coef`` a number or an expression
    text in the axis's identified parameters) or derived in code:
    ``derive = "<name>"`` with ``geometry = { <constant> = number, ... }``, the
    derivation an application supplies (Fly Safe: ``"gimbal_stroke"``,
    :func:`codegen.apps.gimbal.stroke_map`), evaluated at each axis's identified
    parameters by the generator and by the on-target update. ``o``, the
    partner, is formed from the other axis's held readings:
    ``partner.<axis> = { name = gain, ... }`` with one reading (``o = gain x``)
    or three (the median of the three products: one faulty sensor of the other
    axis cannot move it); each gain a number or an expression text in the
    parameters of the axis whose reading it scales (the other axis), e.g.
    ``y_a = "1/L_a"``; default the same reading, gain 1. Expressions are read
    by the design (:func:`codegen.discrete.design.design_firmware`), which also
    checks the axis and reading names."""
    out = {}
    for name, axes in _table_of(tab, where, "readings to { <axis> = [[coef, p, q], ...] }").items():
        loc = f"{where}.{name}"
        axes = dict(_table_of(axes, loc, "axes to [[coef, p, q], ...]"))
        partners = _table_of(axes.pop("partner", {}), f"{loc}.partner", "axes to { reading = gain }")
        derive = None
        if "derive" in axes:
            derive = _derivation(axes.pop("derive"), axes.pop("geometry", {}), loc)
            if axes:
                raise ConfigError(f"{loc}: derived terms (derive = {derive[0]!r}) take no per-axis terms; "
                                  f"remove {sorted(axes)}")
            terms = None            # every axis of the design, from the derivation
        elif "geometry" in axes:
            raise ConfigError(f"{loc}.geometry: only with derive = \"<derivation>\"")
        else:
            terms = {axis: _map_terms(t, f"{loc}.{axis}") for axis, t in axes.items()}
        partner = {axis: ((name, 1.0),) for axis in terms or ()}
        for axis, gains in partners.items():
            ploc = f"{loc}.partner.{axis}"
            if derive is None and axis not in terms:
                raise ConfigError(f"{ploc}: no terms for axis {axis!r} (axes with terms: {sorted(terms)})")
            gains = _table_of(gains, ploc, "readings to gains")
            if len(gains) not in (1, 3):
                raise ConfigError(f"{ploc}: {len(gains)} readings; one (o = gain x) or three (their median)")
            partner[axis] = tuple((r, _number_or_text(g, f"{ploc}.{r}")) for r, g in gains.items())
        out[name] = {"terms": terms, "derive": derive, "partner": partner}
    return out


def _derivation(name, geometry, loc):
    """``(name, ((constant, value), ...))`` of a derived map."""
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{loc}.derive: expected the name of a derivation, got {name!r}")
    geometry = _table_of(geometry, f"{loc}.geometry", "constants to numbers")
    return name, tuple((k, finite_number(v, f"{loc}.geometry.{k}")) for k, v in geometry.items())


def _number_or_text(value, loc):
    """A finite number, or an expression text (read by the design)."""
    if isinstance(value, str):
        if not value.strip():
            raise ConfigError(f"{loc}: empty expression")
        return value
    return finite_number(value, loc)


def _map_terms(terms, loc):
    """The ``[[coef, p, q], ...]`` list of one axis's map (see :func:`_input_maps`)."""
    if not isinstance(terms, list) or not 1 <= len(terms) <= MAX_MAP_TERMS:
        raise ConfigError(f"{loc}: expected a list of 1 to {MAX_MAP_TERMS} terms [coef, p, q]")
    seen, parsed = set(), []
    for i, term in enumerate(terms):
        tloc = f"{loc}[{i}]"
        if not isinstance(term, list) or len(term) != 3:
            raise ConfigError(f"{tloc}: expected [coef, p, q] (coef x^p o^q), got {term!r}")
        coef = _number_or_text(term[0], f"{tloc}[0]")
        p, q = (count(v, f"{tloc}[{k}]", 0, MAX_MAP_POWER) for k, v in ((1, term[1]), (2, term[2])))
        if not 1 <= p + q <= MAX_MAP_POWER:
            raise ConfigError(f"{tloc}: powers p = {p}, q = {q}; 1 <= p + q <= {MAX_MAP_POWER}")
        if (p, q) in seen:
            raise ConfigError(f"{tloc}: the term x^{p} o^{q} appears twice")
        seen.add((p, q))
        parsed.append((coef, p, q))
    return tuple(parsed)


def _adaptive(tab, where):
    """``adaptive = {signal, gain, lowpass_hz[, rate_signal, rate_gain]}`` or
    ``{share, scale}`` of a residual (None when absent); the signals and the
    shared residual are checked against the design by
    :func:`codegen.discrete.evaluation.check_adaptive`."""
    if tab is None:
        return None
    if not isinstance(tab, dict):
        raise ConfigError(f"{where}: expected a table {{ signal = \"<chain signal>\", gain = g, lowpass_hz = f }} "
                          "(optionally rate_signal = \"<chain signal>\", rate_gain = g_r), "
                          "or {{ share = \"<residual>\", scale = k }}")
    if "share" in tab:
        known_keys(tab, ("share", "scale"), where)
        if "scale" not in tab:
            raise ConfigError(f"{where}: share without scale (t = threshold + scale x the shared term)")
        share = tab["share"]
        if not isinstance(share, str) or not share:
            raise ConfigError(f"{where}.share: {share!r} is not a residual name")
        return SharedAdaptive(share, finite_number(tab["scale"], f"{where}.scale", True, (1e-6, 1e6)))
    keys = ("signal", "gain", "lowpass_hz")
    rate_keys = ("rate_signal", "rate_gain")
    known_keys(tab, keys + rate_keys, where)
    missing = [k for k in keys if k not in tab]
    if missing:
        raise ConfigError(f"{where}: missing {missing} (all of {list(keys)} are needed)")
    given = [k for k in rate_keys if k in tab]
    if len(given) == 1:
        raise ConfigError(f"{where}: {given[0]} without {[k for k in rate_keys if k not in tab][0]} "
                          "(a rate term needs both)")
    signal = _signal_name(tab["signal"], f"{where}.signal")
    rate_signal = _signal_name(tab["rate_signal"], f"{where}.rate_signal") if given else None
    rate_gain = finite_number(tab["rate_gain"], f"{where}.rate_gain", True, (1e-12, FLOAT32_MAX)) if given else 0.0
    return AdaptiveThreshold(signal, finite_number(tab["gain"], f"{where}.gain", True, (1e-12, FLOAT32_MAX)),
                             finite_number(tab["lowpass_hz"], f"{where}.lowpass_hz", True), rate_signal, rate_gain)


def _signal_name(value, where):
    if not isinstance(value, str) or not value:
        raise ConfigError(f"{where}: {value!r} is not a signal name")
    return value


def _update_limits(tab, where):
    """``[fdi.update_limits]``: ``relative`` (default 0.5) and per-parameter
    overrides, each > 0: a parameter record's value must lie within design x (1 +- r)."""
    _table_of(tab, where, "(relative = 0.5, or a parameter = its range)")
    unknown = sorted(set(tab) - set(AXIS_PARAMETERS) - {"relative"})
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; 'relative' or parameters {sorted(AXIS_PARAMETERS)}")
    rel = finite_positive(tab.get("relative", 0.5), f"{where}.relative")
    return {n: finite_positive(tab.get(n, rel), f"{where}.{n}") for n in AXIS_PARAMETERS}
