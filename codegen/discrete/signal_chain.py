"""The firmware's signal chain of one axis: raw readings -> preprocessed signals
-> the signals each residual term reads.

* raw inputs: the sensor readings the residual banks need (SI floats), each
  the ``sensor`` of a model signal (``theta_dot_f`` comes from ``theta``);
* analog prefilter ``H(z)``: the configured low-pass biquad on every analog
  reading (``<name>_lp``);
* derived model signals: a model output with a ``source_tf`` (Eq. 12's
  filtered encoder derivative ``theta_dot_f = D(s) theta``) is computed by
  the same discretisation as the residuals, so ``Q_d D_d = (Q D)_d``;
* alignment: the synthesis models see the measured signals unfiltered, so a
  residual whose inputs are partly prefiltered would get a spurious term
  ``Q_k (H - 1) x_k``. ``H`` is scalar and commutes with ``Q``: feeding
  every input of that residual through the same ``H`` gives
  ``sum_k Q_k H x_k = H r``, exactly decoupled, DC fault gain kept. The
  unfiltered inputs of such a residual read an alignment copy ``<name>_lp``.
* sensor dynamics: a sensor whose reading lags the physical signal (the
  IMU's estimate of beta: ``y = D(s) beta``, lag and delay) is modelled as
  ``D`` on that reading. By the same argument, passing the residual's other
  inputs through ``D`` gives ``sum_k Q_k D x_k = D r``: the lag no longer
  leaves a motion-proportional term in the residual. The other inputs read
  a copy ``<name>_as_<sensor>``; the DC gains are kept (``D(0) = 1``).
* input maps: a reading whose relation to the model's signal is a known
  static nonlinearity (the IMU's beta against the stroke the linear model
  sees as ``L_a beta``: the gimbal's kinematics, both angles) is corrected
  first, ``<name>_map = x + sum_k c_k x^p_k o^q_k``: a static map, applied
  before every filter. ``o``, the partner, comes from the other axis's held
  readings at the previous sample: ``g x`` of one, or the median of ``g_j x_j``
  over three (beta, stroke and motor angle each say where the other nozzle
  is; the median ignores one faulty sensor, which would otherwise carry a
  fault of one axis into the other's residuals).
"""
from __future__ import annotations

import operator
from dataclasses import dataclass

import numpy as np

from codegen.discrete.discretize import discretize_tf, lag_section, lowpass_section, parameter_values

LOWPASS_SUFFIX = "_lp"
SENSOR_ALIGNMENT = "_as_"
MAP_SUFFIX = "_map"


@dataclass(frozen=True)
class InputMap:
    """``y = x + sum_k c_k x^p_k o^q_k`` (float64 design values; ``o``: the
    partner, formed from the other axis's held readings one sample earlier:
    ``partner`` = ``((reading, gain),)`` gives ``gain x``, three pairs the median).

    ``terms``: ``((c, p, q), ...)``, the same ``(p, q)`` sequence on every
    axis of a design (the C evaluates one term list). Evaluation order, in
    the C and both references: ``y = x``, then per term ``y = y + c m``
    with ``m = X_p O_q`` (``X_1 = x``, ``X_k = X_(k-1) x``; a power 0 leaves
    the other factor alone)."""

    name: str
    reading: str
    terms: tuple
    partner: tuple = ()  # ((reading, gain), ...) of the other axis: o = gain x, or the median of three
    order = 0

    @property
    def cross(self):
        """True when a term reads the other axis."""
        return any(q for _, _, q in self.terms)

    @property
    def b(self):
        return tuple(tuple(t) for t in self.terms)

    @property
    def a(self):
        return ()

    def coefficients32(self):
        """The term coefficients as float32, in term order (the C's table pads them to five)."""
        return np.array([c for c, _, _ in self.terms], np.float64).astype(np.float32)


def power_product(x, o, p, q, mul=operator.mul):
    """``X_p O_q`` of :class:`InputMap`, each product ``mul(a, b)`` (default
    ``a * b`` in the dtype of ``x`` and ``o``; the q31 map passes its Q31 product)."""
    xp = op = None
    for _ in range(p):
        xp = x if xp is None else mul(xp, x)
    for _ in range(q):
        op = o if op is None else mul(op, o)
    return op if xp is None else (xp if op is None else mul(xp, op))


@dataclass(frozen=True)
class DerivedSignal:
    """``name = section(source)``; ``role``: "prefilter", "model" or "alignment"."""

    name: str
    source: str
    section: object
    role: str


@dataclass(frozen=True)
class SignalChain:
    """Raw inputs, derived signals (in evaluation order) and the signal read by
    each residual term: ``routes[residual] = (signal per used input)``."""

    raw_inputs: tuple
    derived: tuple
    routes: dict

    @property
    def signals(self):
        """All signal names: raw inputs first, then derived, in evaluation order."""
        return self.raw_inputs + tuple(d.name for d in self.derived)

    def index(self, name):
        return self.signals.index(name)

    def depends_on(self, signal):
        """Raw inputs that ``signal`` is computed from."""
        if signal in self.raw_inputs:
            return {signal}
        d = next(d for d in self.derived if d.name == signal)
        return self.depends_on(d.source)

    def levels(self):
        """Derived signals grouped so that each group reads only earlier groups."""
        level = {n: 0 for n in self.raw_inputs}
        for d in self.derived:
            level[d.name] = level[d.source] + 1
        top = max((level[d.name] for d in self.derived), default=0)
        return [tuple(d for d in self.derived if level[d.name] == k) for k in range(1, top + 1)]


def build_signal_chain(banks, preprocessing, Ts, analog_inputs, align=True, K=None,
                       method="tustin", raw_inputs=(), sensor_dynamics=None, input_maps=None, keep=()):
    """The chain of one axis for ``banks`` (iterable of FDIBank).

    ``preprocessing``: :class:`~codegen.config.Preprocessing` (analog low-pass
    cut-off/Q); ``analog_inputs``: names of the readings that go through it;
    ``align``: route the unfiltered inputs of a residual with prefiltered ones
    through alignment copies; ``K``/``method``: the residuals' discretisation;
    ``raw_inputs``: readings the chain takes first, in this order (a user
    model's C takes all its outputs and controls); a model signal named there
    is read as given, not derived from its ``source``; the banks' other
    sensors follow in the order the residuals need them; ``sensor_dynamics``:
    ``{raw reading: (lag s, delay s)}`` of the sensors that lag (see above);
    ``input_maps``: ``{raw reading: (((c, p, q), ...), ((partner reading, gain), ...))}``
    of this axis (see above); ``keep``: derived signals computed even if no
    residual reads them (the signals of adaptive thresholds). Any other derived
    signal no residual reads (a model output outside every used row, as Fly
    Safe's ``theta_dot_f`` in the default banks) is not computed.
    """
    analog = set(analog_inputs)
    maps = input_maps or {}
    raw, derived, model_signal = list(raw_inputs), {}, {}

    def add_raw(name):
        if name not in raw:
            raw.append(name)

    def lowpass(src, role):
        name = src + LOWPASS_SUFFIX
        if name not in derived:
            derived[name] = DerivedSignal(name, src, lowpass_section(
                name, src, preprocessing.analog_lowpass_hz, preprocessing.analog_lowpass_q, Ts), role)
        return name

    # the chain signal that carries each model signal, before alignment
    for bank in banks:
        for filt in bank:
            m = filt.model
            sigs = {s.name: s for s in list(m.outputs) + list(m.controls)}
            for name in filt.inputs:
                if name in model_signal:
                    continue
                sig = sigs[name]
                sensor = name if name in raw_inputs else sig.sensor
                add_raw(sensor)
                src = sensor
                if sensor in maps:
                    src = sensor + MAP_SUFFIX
                    terms, partner = maps[sensor]
                    derived.setdefault(src, DerivedSignal(src, sensor, InputMap(src, sensor, terms, partner), "map"))
                src = lowpass(src, "prefilter") if sensor in analog else src
                if sig.source is not None and sensor != name:
                    if name not in derived:
                        section = discretize_tf(name, src, sig.source_tf, filt.s, parameter_values(m),
                                                Ts, method, K)
                        derived[name] = DerivedSignal(name, src, section, "model")
                    src = name
                model_signal[name] = src
    routes = {}
    for bank in banks:
        for filt in bank:
            sigs = [model_signal[n] for n in filt.used_inputs]
            filtered = [_is_prefiltered(s, derived) for s in sigs]
            if align and any(filtered) and not all(filtered):
                sigs = [s if f else lowpass(s, "alignment") for s, f in zip(sigs, filtered)]
            routes[filt.name] = tuple(_sensor_aligned(filt.name, sigs, derived, sensor_dynamics or {},
                                                      Ts, method, K))
    read = _read_signals([s for r in routes.values() for s in r] + list(keep), derived)
    order = [n for n in _topological(raw, derived) if n in read]
    return SignalChain(tuple(raw), tuple(derived[n] for n in order), routes)


def _read_signals(signals, derived):
    """The derived signals that ``signals`` are, or are computed from."""
    out = set()
    for signal in signals:
        while signal in derived and signal not in out:
            out.add(signal)
            signal = derived[signal].source
    return out


def _raw_of(signal, derived):
    while signal in derived:
        signal = derived[signal].source
    return signal


def _sensor_aligned(residual, sigs, derived, dynamics, Ts, method, K):
    """The route of one residual with its inputs aligned to the dynamics of
    the lagging sensor it reads (at most one such sensor per residual)."""
    lagging = sorted({_raw_of(x, derived) for x in sigs} & set(dynamics))
    if not lagging:
        return sigs
    if len(lagging) > 1:
        raise ValueError(f"residual {residual} reads several sensors with dynamics {lagging}; "
                         "their alignment is not defined")
    sensor = lagging[0]
    out = []
    for x in sigs:
        if _raw_of(x, derived) == sensor:
            out.append(x)
            continue
        name = f"{x}{SENSOR_ALIGNMENT}{sensor}"
        if name not in derived:
            lag, delay = dynamics[sensor]
            derived[name] = DerivedSignal(name, x, lag_section(name, x, lag, delay, Ts, method, K),
                                          "sensor_alignment")
        out.append(name)
    return out


def _is_prefiltered(signal, derived):
    while signal in derived:
        d = derived[signal]
        if d.role in ("prefilter", "alignment"):
            return True
        signal = d.source
    return False


def _topological(raw, derived):
    done, order = set(raw), []
    pending = list(derived)
    while pending:
        for name in pending:
            if derived[name].source in done:
                order.append(name)
                done.add(name)
                pending.remove(name)
                break
    return order


def signal_descriptions(chain):
    """One line per signal of the chain (for the report and the C comments)."""
    out = {n: "raw reading (SI)" for n in chain.raw_inputs}
    for d in chain.derived:
        what = {"prefilter": "analog low-pass of", "model": "model signal (Eq. 12 filter) of",
                "map": "input map (polynomial in it and the other axis's partner) of",
                "alignment": "alignment low-pass of",
                "sensor_alignment": f"{d.name.rsplit(SENSOR_ALIGNMENT, 1)[-1]} sensor dynamics applied to"}[d.role]
        out[d.name] = f"{what} {d.source}"
    return out

