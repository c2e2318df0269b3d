"""The discrete firmware design: everything the emitter and the Python
reference execute, as plain data.

``design_firmware(config)`` = per axis: the signal chain (raw readings,
prefilters, Eq. 12 derivative, alignment copies), per bank the discretised
residual sections, their limits and the decision logic (Table 2), and the
raw-input validity ranges; plus the sample time and a SHA-256 digest of the
model structure, the parameter values, the settings and the coefficients:
the digest is the SHA-256 of ``description``, the canonical JSON text that the
generators write beside the C as ``design.json`` (two versions diff by number).
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from codegen.config import ConfigError
from codegen.config.fdi import AdaptiveThreshold
from codegen.discrete.coefficients import (axis_program, canonical_sections, constant_value, execute_extras,
                                           extras_values, model_values, program_values)
from codegen.discrete.discretize import DiscretizationError, discretize_filter, tustin_constant
from codegen.discrete.evaluation import (MAX_RAW_INPUTS_PER_AXIS, check_adaptive, check_coverage,
                                         decision_logic)
from codegen.discrete.gimbal import DERIVATIONS
from codegen.discrete.input_maps import map_expressions, map_values
from codegen.discrete.signal_chain import build_signal_chain
from codegen.fdi.analysis import decision_table

SCHEMA_VERSION = 1
#: highest residual order the generated C realises (one Direct-Form-I biquad)
MAX_SECTION_ORDER = 2


@dataclass(frozen=True)
class BankDesign:
    """One residual bank of one axis.

    ``sections``: discretised residuals (bank order); ``limits``: their
    :class:`~codegen.discrete.evaluation.ResidualLimits`; ``logic``: Table 2 masks;
    ``depends``: per residual, bit mask of the axis's raw inputs it reads;
    ``units``: per residual its unit (:attr:`~codegen.fdi.bank.ResidualFilter.unit`,
    "" when the filter is not DC-normalised to a fault), the threshold's too.
    """

    name: str
    sections: tuple
    limits: tuple
    logic: object
    depends: tuple
    orders: tuple
    units: tuple = ()

    @property
    def names(self):
        """The residual names, bank order."""
        return tuple(s.name for s in self.sections)


@dataclass(frozen=True)
class AxisDesign:
    name: str
    chain: object
    banks: tuple
    input_range: tuple  # per raw input (lo, hi)
    update: object = None  # codegen.discrete.coefficients.UpdateProgram (Tustin): the canonical coefficient computation
    parameters: tuple = ()  # (name, value) the axis's program inputs were taken at
    maps: object = None  # codegen.discrete.input_maps.AxisMaps: the input maps' terms and gains as expressions


@dataclass(frozen=True)
class FirmwareDesign:
    """The whole generated FDI: axes x banks, at ``sample_time`` (s)."""

    name: str
    sample_rate_hz: float
    sample_time: float
    axes: tuple
    settings: object
    digest: str
    schema_version: int = SCHEMA_VERSION
    description: str = field(default="", repr=False)  # canonical JSON text, SHA-256 = digest
    tustin_k: float = None  # the residuals' Tustin constant K (1/s), None for ZOH (the C names it)

    @property
    def raw_inputs(self):
        """``(axis, input)`` in the batch layout order."""
        return tuple((a.name, n) for a in self.axes for n in a.chain.raw_inputs)

    @property
    def residuals(self):
        """``(axis, bank, residual)`` in the batch layout order."""
        return tuple((a.name, b.name, s.name) for a in self.axes for b in a.banks for s in b.sections)

    @property
    def banks(self):
        """``(axis, bank)`` in the batch layout order (one status word each)."""
        return tuple((a.name, b.name) for a in self.axes for b in a.banks)

    @property
    def signals(self):
        """``(axis, signal)`` of every chain signal, in the batch layout order."""
        return tuple((a.name, n) for a in self.axes for n in a.chain.signals)

    def threshold(self, axis, residual):
        for a in self.axes:
            for b in a.banks:
                for s, lim in zip(b.sections, b.limits):
                    if a.name == axis and s.name == residual:
                        return lim.threshold
        raise KeyError((axis, residual))


def design_firmware(config, banks, settings=None, raw_inputs=(), derivations=None):
    """Discretise and assemble the firmware design of ``config``.

    ``banks``: ``{axis: {bank name: FDIBank}}`` (Fly Safe's:
    :func:`codegen.apps.fly_safe.fly_safe_design`); ``settings``:
    :class:`~codegen.discrete.evaluation.FDISettings` (default: the config's ``[fdi]``);
    ``raw_inputs``: readings every axis takes first, in this order
    (:func:`~codegen.discrete.signal_chain.build_signal_chain`);
    ``derivations``: the input-map derivations a ``derive = "<name>"`` may
    name (:func:`codegen.discrete.input_maps.map_expressions`; default: the
    built-in ones, :data:`codegen.discrete.gimbal.DERIVATIONS`).
    """
    if settings is None:
        settings = config.required("fdi")
    Ts = _exact_period(config.sample_rate_hz)
    K = tustin_constant(Ts, 2 * math.pi * settings.prewarp_hz if settings.prewarp_hz else None)
    filters_of = {axis: [f for bank in axis_banks.values() for f in bank] for axis, axis_banks in banks.items()}
    maps = map_expressions(settings, list(banks), {a: _parameter_symbols(fs) for a, fs in filters_of.items()},
                           DERIVATIONS if derivations is None else derivations, config.path)
    programs, extras = {}, {}
    for axis, filters in filters_of.items():
        for f in filters:
            if f.order > MAX_SECTION_ORDER:
                raise DiscretizationError(
                    f"residual {f.name} (spec {list(f.spec)} over {f.model.fault_names}) has order {f.order}; the "
                    f"generated C runs one biquad per residual (order <= {MAX_SECTION_ORDER}): choose a row that "
                    "decouples fewer signals, or a model of lower order")
        # the on-target update recomputes coefficients (and the input maps' parameter-dependent
        # terms) from the parameters: only for a bank whose every row is closed form in them
        # (a numeric row, approximate synthesis, would stay fixed)
        closed = all(getattr(f, "closed_form", True) for f in filters)
        wanted = maps[axis].extras()
        programs[axis] = axis_program(filters, K, wanted) if settings.method == "tustin" and closed else None
        extras[axis] = (execute_extras(programs[axis], model_values(filters)) if programs[axis] is not None
                        else extras_values(wanted, model_values(filters)))
    axes = []
    for axis, axis_banks in banks.items():
        filters, program = filters_of[axis], programs[axis]
        other = next((a for a in banks if a != axis), None)
        adaptive = [settings.residuals[f.name].adaptive for b in axis_banks.values() for f in b
                    if f.name in settings.residuals
                    and isinstance(settings.residuals[f.name].adaptive, AdaptiveThreshold)]
        chain = build_signal_chain(axis_banks.values(), config.preprocessing, Ts, settings.analog_inputs,
                                   settings.align_prefilters, K, settings.method, raw_inputs,
                                   settings.sensor_dynamics, map_values(maps, axis, other, extras, constant_value),
                                   keep=[n for a in adaptive for n in a.signals])
        if len(chain.raw_inputs) > MAX_RAW_INPUTS_PER_AXIS:
            raise ConfigError(f"{config.path}: axis {axis} reads {len(chain.raw_inputs)} raw inputs; "
                              f"the status word holds {MAX_RAW_INPUTS_PER_AXIS}")
        names = [f.name for f in filters]
        check_coverage(settings, names, chain.raw_inputs, config.path)
        check_adaptive(settings, [[f.name for f in b] for b in axis_banks.values()], chain.signals, config.path)
        bank_designs = []
        for bname, bank in axis_banks.items():
            sections = tuple(discretize_filter(f, Ts, settings.method, K) for f in bank)
            if program is not None:     # the emitted table = the on-target update's computation
                sections = canonical_sections(filters, sections, program)
            depends = tuple(sum(1 << chain.raw_inputs.index(r) for sig in chain.routes[f.name]
                                for r in chain.depends_on(sig)) for f in bank)
            bank_designs.append(BankDesign(bname, sections, tuple(settings.residuals[f.name] for f in bank),
                                           decision_logic(decision_table(bank)), depends,
                                           tuple(f.order for f in bank), tuple(f.unit for f in bank)))
        axes.append(AxisDesign(axis, chain, tuple(bank_designs),
                               tuple(settings.input_range[n] for n in chain.raw_inputs), program,
                               program_values(filters, program), maps[axis]))
    _check_partners(axes, config.path)
    read = {n for ax in axes for n in ax.chain.raw_inputs}
    for key, names in (("analog_inputs", settings.analog_inputs), ("sensor_dynamics", settings.sensor_dynamics),
                       ("input_maps", settings.input_maps)):
        unknown = [n for n in names if n not in read]
        if unknown:
            raise ConfigError(f"{config.path} [fdi].{key}: {unknown} not read by the FDI; "
                              f"its raw readings are {sorted(read)}")
    design = FirmwareDesign(config.name, float(config.sample_rate_hz), float(Ts), tuple(axes), settings, "")
    text = canonical_json(config, banks, design)
    return FirmwareDesign(design.name, design.sample_rate_hz, design.sample_time, design.axes, settings,
                          hashlib.sha256(text.encode()).hexdigest(), description=text,
                          tustin_k=float(K) if settings.method == "tustin" else None)


def _parameter_symbols(filters):
    """``{name: Symbol}`` of the parameters of the filters' models."""
    return {str(sym): sym for f in filters for sym in f.model.parameters}


def _check_partners(axes, path):
    """Every partner reading of an input map is a raw reading of the axes."""
    for ax in axes:
        for d in ax.chain.derived:
            if d.role == "map" and d.section.cross:
                unknown = [r for r, _ in d.section.partner if r not in ax.chain.raw_inputs]
                if unknown:
                    raise ConfigError(f"{path} [fdi.input_maps.{d.source}].partner.{ax.name}: {unknown} not read by "
                                      f"the FDI; its raw readings are {list(ax.chain.raw_inputs)}")


def _exact_period(rate_hz):
    """1/rate as an exact Fraction of the decimal rate (1000.0 Hz -> 1/1000 s)."""
    return 1 / Fraction(repr(float(rate_hz)))


def canonical_description(config, banks, design):
    """The JSON-able content the digest covers: schema, rate, preprocessing,
    every axis's identified parameters, bank structure (filters, used inputs,
    orders, specs), the settings and the float64 coefficients."""
    pre = config.preprocessing
    out = {"schema": design.schema_version, "name": design.name, "sample_rate_hz": design.sample_rate_hz,
           "preprocessing": [pre.analog_lowpass_hz, pre.analog_lowpass_q,
                             pre.encoder_derivative_lowpass_hz, pre.encoder_derivative_lowpass_q],
           "settings": design.settings.as_dict(), "axes": {}}
    for ax in design.axes:
        entry = {"parameters": {k: repr(v) for k, v in sorted(config.axes[ax.name].items())},
                 "raw_inputs": list(ax.chain.raw_inputs),
                 "derived": [[d.name, d.source, d.role, d.section.b, d.section.a] for d in ax.chain.derived],
                 "banks": {}}
        for b in ax.banks:
            filters = banks[ax.name][b.name]
            entry["banks"][b.name] = [
                {"name": f.name, "model": f.model.name, "spec": list(f.spec), "order": f.order,
                 "inputs": list(s.inputs), "route": list(ax.chain.routes[f.name]),
                 "b": s.b, "a": s.a}
                for f, s in zip(filters, b.sections)]
        out["axes"][ax.name] = entry
    return out


def canonical_json(config, banks, design):
    """:func:`canonical_description` as the text the digest hashes and
    ``design.json`` holds: sorted keys, one value a line (indent 1), floats in
    Python's shortest round-trip form (``repr``), ASCII, a final newline."""
    return json.dumps(canonical_description(config, banks, design), sort_keys=True, indent=1,
                      default=_json_default) + "\n"


def _json_default(obj):
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    raise TypeError(f"not JSON-able: {obj!r}")
