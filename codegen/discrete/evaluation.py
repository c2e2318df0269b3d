"""Residual evaluation: the ``[fdi]`` settings of a configuration, the
decision logic of a bank (Table 2 as bit masks), and the status word.

Per residual ``i`` and sample ``n`` (persistence counter ``c_i``, limit ``N_i``,
threshold ``t_i``)::

    inhibited_i : c_i = 0, fired_i = 0
    |r_i| > t_i : c_i = min(c_i + 1, N_i); fired_i = 1 if c_i == N_i
    otherwise   : c_i = max(c_i - 1, 0);   fired_i = 0 if c_i == 0

an up/down counter: a residual fires after ``N_i`` net samples over its
threshold and releases after as many under it.

Adaptive threshold (``[fdi.residuals.<name>] adaptive = {signal, gain,
lowpass_hz}``, optional): for model error that grows with the motion the
threshold is a floor plus a term proportional to a filtered magnitude of a
chain signal ``s`` (same axis)::

    m_n = p m_{n-1} + (1 - p) |s_n|,   p = exp(-2 pi f_c T)   (m_{-1} = 0)
    t_n = t_i + g m_n

(one pole, DC gain 1, the matched discretisation of ``w_c/(s + w_c)``); the
C keeps ``g m_n`` as its state (coefficients ``b = g (1 - p)``, ``a = p``).
Without ``adaptive`` the threshold is the fixed ``t_i`` and the C is the same
as before the option existed. A residual is inhibited for
``inhibit_samples`` samples after init and after any invalid sample of a raw
input it depends on (the held value's step must settle).

The fired pattern ``p`` (bit ``i`` = residual ``i`` of the bank) is then
classified against the decision table: fault ``k`` matches when
``must_k <= p <= may_k`` (``must_k``: entries 1, ``may_k``: entries 1 or -1).

============  =====  =========================================================
state         value  when
============  =====  =========================================================
HEALTHY       0      nothing fired
DETECTED      1      fired, no row matches, but ``p <= may_k`` for some fault
                     (consistent with one fault still developing)
ISOLATED      2      exactly one row matches: the fault index is set
NOT_ISOLABLE  3      several rows match, or ``p`` fits no single fault
                     (several faults: weak isolation, Table 2)
INHIBITED     4      some residual of the bank is inhibited (warm-up, invalid input)
============  =====  =========================================================

Isolation hold (``[fdi] isolation_hold_samples`` = ``H``, default 0): a bank
reports "isolated" only once its fired pattern has been unchanged for ``H``
samples; before, the state is "detected" (fault index 15, MULTIPLE kept).
Residuals of one fault cross their thresholds at different times, so a
pattern seen on its way to the final one names no fault. Nothing latches:
the status follows the counters, and a fault that clears releases its
residuals after their persistence.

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
from dataclasses import dataclass, field

import numpy as np

from codegen.config import AXIS_PARAMETERS, FLOAT32_MAX, ConfigError, finite_number, finite_positive
from codegen.discrete.discretize import METHODS

HEALTHY, DETECTED, ISOLATED, NOT_ISOLABLE, INHIBITED = range(5)
STATE_NAMES = ("healthy", "detected", "isolated", "not_isolable", "inhibited")
NO_FAULT = 15
MAX_RESIDUALS_PER_BANK = 8
MAX_RAW_INPUTS_PER_AXIS = 8
MAX_FAULTS_PER_BANK = 15
MAX_PERSISTENCE = 65535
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


@dataclass(frozen=True)
class AdaptiveThreshold:
    """``t_n = threshold + gain * m_n``, ``m_n`` the one-pole low-pass
    (``lowpass_hz``, Hz) of ``|signal|`` (a chain signal of the same axis);
    ``gain`` in residual units per signal unit (SI)."""

    signal: str
    gain: float
    lowpass_hz: float

    def pole(self, sample_time):
        """``p = exp(-2 pi f_c T)`` (float64)."""
        return math.exp(-2.0 * math.pi * self.lowpass_hz * float(sample_time))

    def coefficients(self, sample_time):
        """``(b, a) = (g (1 - p), p)`` of ``g m_n = b |s_n| + a g m_{n-1}`` (float64)."""
        p = self.pole(sample_time)
        return self.gain * (1.0 - p), p

    def as_dict(self):
        return {"signal": self.signal, "gain": self.gain, "lowpass_hz": self.lowpass_hz}


@dataclass(frozen=True)
class ResidualLimits:
    """Threshold (residual units) and persistence (samples) of one residual;
    ``adaptive``: an :class:`AdaptiveThreshold` added to the threshold, or None."""

    threshold: float
    persistence: int
    adaptive: AdaptiveThreshold | None = None

    def as_list(self):
        """``[threshold, persistence]`` (+ the adaptive table when set): the digest's view."""
        out = [self.threshold, self.persistence]
        return out + [self.adaptive.as_dict()] if self.adaptive is not None else out


@dataclass(frozen=True)
class FDISettings:
    """The ``[fdi]`` table: code generation and residual evaluation settings."""

    analog_inputs: tuple
    align_prefilters: bool
    method: str
    prewarp_hz: float
    inhibit_samples: int
    input_range: dict  # raw input -> (lo, hi), SI
    residuals: dict  # residual name -> ResidualLimits
    isolation_hold: int = 0  # samples a fired pattern must hold before "isolated" (0: at once)
    # parameter -> relative half-range r of a parameter record: design x (1 +- r)
    update_limits: dict = field(default_factory=dict)
    # raw reading -> (lag s, delay s) of a sensor that lags (signal_chain: sensor dynamics)
    sensor_dynamics: dict = field(default_factory=dict)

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
        return out




def _count(val, where, lo, hi):
    if isinstance(val, bool) or not isinstance(val, int) or not lo <= val <= hi:
        raise ConfigError(f"{where}: {val!r} must be an integer in [{lo}, {hi}]")
    return int(val)


#: the keys of ``[fdi]``
FDI_KEYS = ("analog_inputs", "align_prefilters", "discretization", "inhibit_samples", "isolation_hold_samples",
            "input_range", "residuals", "update_limits", "sensor_dynamics")


def load_fdi_settings(config):
    """Read and check ``[fdi]`` of a :class:`~codegen.config.BenchConfig`."""
    where = f"{config.path} [fdi]"
    fdi = config.raw.get("fdi")
    if not isinstance(fdi, dict):
        raise ConfigError(f"{where}: missing table [fdi] (thresholds, persistence, input ranges; "
                          "see configs/fly_safe.toml)")
    unknown = sorted(set(fdi) - set(FDI_KEYS))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; expected {list(FDI_KEYS)}")
    analog = fdi.get("analog_inputs", [])
    if not isinstance(analog, list) or not all(isinstance(a, str) for a in analog):
        raise ConfigError(f"{where}.analog_inputs: expected a list of signal names")
    disc = fdi.get("discretization", {})
    method = disc.get("method", "tustin")
    if method not in METHODS:
        raise ConfigError(f"{where}.discretization.method: {method!r}; choose one of {list(METHODS)}")
    prewarp = finite_number(disc.get("prewarp_hz", 0.0), f"{where}.discretization.prewarp_hz")
    if not 0 <= prewarp < config.sample_rate_hz / 2:
        raise ConfigError(f"{where}.discretization.prewarp_hz: {prewarp} must be 0 (none) or "
                          f"below the Nyquist frequency {config.sample_rate_hz / 2} Hz")
    align = fdi.get("align_prefilters", True)
    if not isinstance(align, bool):
        raise ConfigError(f"{where}.align_prefilters: {align!r} is not true/false")
    inhibit = _count(fdi.get("inhibit_samples"), f"{where}.inhibit_samples", 1, MAX_PERSISTENCE)
    hold = _count(fdi.get("isolation_hold_samples", 0), f"{where}.isolation_hold_samples", 0, MAX_PERSISTENCE)
    ranges = {}
    for name, val in (fdi.get("input_range") or {}).items():
        loc = f"{where}.input_range.{name}"
        if not (isinstance(val, list) and len(val) == 2):
            raise ConfigError(f"{loc}: expected [low, high]")
        lo, hi = (finite_number(v, loc) for v in val)
        if not lo < hi:
            raise ConfigError(f"{loc}: low {lo} is not below high {hi}")
        ranges[name] = (lo, hi)
    residuals = {}
    for name, tab in (fdi.get("residuals") or {}).items():
        loc = f"{where}.residuals.{name}"
        if not isinstance(tab, dict):
            raise ConfigError(f"{loc}: expected a table with threshold and persistence")
        if "threshold" not in tab or "persistence" not in tab:
            raise ConfigError(f"{loc}: needs both 'threshold' and 'persistence'")
        unknown = sorted(set(tab) - {"threshold", "persistence", "adaptive"})
        if unknown:
            raise ConfigError(f"{loc}: unknown key(s) {unknown}; expected threshold, persistence, adaptive")
        residuals[name] = ResidualLimits(finite_number(tab["threshold"], f"{loc}.threshold", True, (0, FLOAT32_MAX)),
                                         _count(tab["persistence"], f"{loc}.persistence", 1, MAX_PERSISTENCE),
                                         _adaptive(tab.get("adaptive"), f"{loc}.adaptive", config.sample_rate_hz))
    return FDISettings(tuple(analog), align, method, prewarp, inhibit, ranges, residuals, hold,
                       _update_limits(fdi.get("update_limits", {}), f"{where}.update_limits"),
                       _sensor_dynamics(fdi.get("sensor_dynamics", {}), f"{where}.sensor_dynamics",
                                        1.0 / config.sample_rate_hz))


def _sensor_dynamics(tab, where, Ts):
    """``{reading: (lag s, delay s)}`` of ``[fdi.sensor_dynamics]``: each lag and
    delay >= 0 and below 1 s, not both 0."""
    if not isinstance(tab, dict):
        raise ConfigError(f"{where}: expected a table of readings to {{ lag_s, delay_s }}")
    out = {}
    for name, val in tab.items():
        loc = f"{where}.{name}"
        if not isinstance(val, dict) or set(val) - {"lag_s", "delay_s"}:
            raise ConfigError(f"{loc}: expected {{ lag_s = ..., delay_s = ... }} (seconds)")
        lag, delay = (finite_number(val.get(k, 0.0), f"{loc}.{k}") for k in ("lag_s", "delay_s"))
        if not (0 <= lag < 1 and 0 <= delay < 1) or lag == delay == 0:
            raise ConfigError(f"{loc}: lag_s {lag} and delay_s {delay} must be in [0, 1) s, not both 0")
        if delay and delay < Ts:
            raise ConfigError(f"{loc}.delay_s: {delay} s is below one sample ({Ts} s)")
        out[name] = (lag, delay)
    return out


def _adaptive(tab, where, rate_hz):
    """``adaptive = {signal, gain, lowpass_hz}`` of a residual (None when absent);
    the signal's existence is checked against the chain by :func:`check_adaptive`."""
    if tab is None:
        return None
    if not isinstance(tab, dict):
        raise ConfigError(f"{where}: expected a table {{ signal = \"<chain signal>\", gain = g, lowpass_hz = f }}")
    keys = ("signal", "gain", "lowpass_hz")
    unknown = sorted(set(tab) - set(keys))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; expected {list(keys)}")
    missing = [k for k in keys if k not in tab]
    if missing:
        raise ConfigError(f"{where}: missing {missing} (all of {list(keys)} are needed)")
    signal = tab["signal"]
    if not isinstance(signal, str) or not signal:
        raise ConfigError(f"{where}.signal: {signal!r} is not a signal name")
    gain = finite_number(tab["gain"], f"{where}.gain", True, (1e-12, FLOAT32_MAX))
    fc = finite_number(tab["lowpass_hz"], f"{where}.lowpass_hz", True)
    if not fc < rate_hz / 2:
        raise ConfigError(f"{where}.lowpass_hz: {fc} Hz is not below the Nyquist frequency {rate_hz / 2} Hz")
    return AdaptiveThreshold(signal, gain, fc)


def _update_limits(tab, where):
    """``[fdi.update_limits]``: ``relative`` (default 0.5) and per-parameter
    overrides, each > 0: a parameter record's value must lie within design x (1 +- r)."""
    if not isinstance(tab, dict):
        raise ConfigError(f"{where}: expected a table (relative = 0.5, or a parameter = its range)")
    unknown = sorted(set(tab) - set(AXIS_PARAMETERS) - {"relative"})
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; 'relative' or parameters {sorted(AXIS_PARAMETERS)}")
    rel = finite_positive(tab.get("relative", 0.5), f"{where}.relative")
    return {n: finite_positive(tab.get(n, rel), f"{where}.{n}") for n in AXIS_PARAMETERS}


def check_coverage(settings, residual_names, raw_inputs, where):
    """Every residual needs limits and every raw input a validity range."""
    missing = [n for n in residual_names if n not in settings.residuals]
    if missing:
        raise ConfigError(f"{where} [fdi.residuals]: no threshold/persistence for {missing}")
    missing = [n for n in raw_inputs if n not in settings.input_range]
    if missing:
        raise ConfigError(f"{where} [fdi.input_range]: no validity range for {missing}")


def check_adaptive(settings, residual_names, signals, where):
    """The signal of every adaptive threshold is a chain signal of the axis."""
    for name in residual_names:
        ad = settings.residuals[name].adaptive
        if ad is not None and ad.signal not in signals:
            raise ConfigError(f"{where} [fdi].residuals.{name}.adaptive.signal: {ad.signal!r} is not a "
                              f"signal of the chain; choose one of {list(signals)}")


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


def decision_logic(table):
    """Bit masks from a :class:`~codegen.fdi.analysis.DecisionTable`."""
    n = len(table.residuals)
    if n > MAX_RESIDUALS_PER_BANK or len(table.faults) > MAX_FAULTS_PER_BANK:
        raise ConfigError(f"bank of {n} residuals and {len(table.faults)} faults exceeds the status "
                          f"word ({MAX_RESIDUALS_PER_BANK} residuals, {MAX_FAULTS_PER_BANK} faults)")
    must = tuple(sum(1 << i for i, e in enumerate(row) if e == 1) for row in table.entries)
    may = tuple(sum(1 << i for i, e in enumerate(row) if e != 0) for row in table.entries)
    return DecisionLogic(tuple(table.residuals), tuple(table.faults), must, may, tuple(table.modelled))
