"""The input maps of a design as expressions of the axes' identified parameters.

An input map turns a reading ``x`` into ``x + sum_k c_k x^p_k o^q_k``
(:class:`~codegen.discrete.signal_chain.InputMap`); ``o`` is formed from the
other axis's readings, each times a partner gain. Neither the term
coefficients ``c_k`` nor the partner gains are copied numbers when they follow
from the physics: a ``[fdi.input_maps]`` entry gives them

* derived in code (``derive = "<name>"``, ``geometry = {...}``): the
  application's derivation (Fly Safe: :func:`codegen.apps.gimbal.stroke_terms`)
  returns each axis's terms as sympy expressions of that axis's parameter
  symbols and the exact geometry;
* or written out, each a number or an expression text in the axis's
  parameters (the checked grammar of :mod:`codegen.fdi.expressions`).

A partner gain scales a reading of the *other* axis, so it is an expression
in that axis's parameters (``y_a = "1/L_a"``: the other axis's stroke as its
deflection).

:func:`map_expressions` resolves them per axis: :class:`AxisMaps` holds, per
mapped reading, the term expressions of the axis's own map and the partner
gains its readings get in the other axis's map. The ones that depend on a
parameter are executed by the axis's coefficient program
(:func:`codegen.discrete.coefficients.axis_program`, ``extras``), so the
generator and the on-target update compute them with the same double
operations; the constant ones are evaluated once here, by the same lowering.
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from codegen.config import ConfigError
from codegen.config.fdi import MAX_MAP_TERMS
from codegen.fdi.expressions import ExpressionError, parse_expression

#: program output names: ``map:<reading>:<term>`` and ``partner:<reading>:<k>``
MAP_TERM, PARTNER_GAIN = "map", "partner"


@dataclass(frozen=True)
class AxisMaps:
    """One axis's map expressions: ``terms[reading]`` the ``(c, p, q)`` of its
    own map (``c`` a sympy expression of its parameters), ``gains[reading]``
    the ``(partner reading, gain)`` pairs its readings get in the *other*
    axis's map of ``reading`` (gain: an expression of this axis's parameters)."""

    terms: dict
    gains: dict

    def extras(self):
        """``[(output name, expression)]`` of every parameter-dependent term and gain."""
        out = [(f"{MAP_TERM}:{r}:{j}", c) for r, terms in self.terms.items()
               for j, (c, _, _) in enumerate(terms) if c.free_symbols]
        out += [(f"{PARTNER_GAIN}:{r}:{k}", g) for r, gains in self.gains.items()
                for k, (_, g) in enumerate(gains) if g.free_symbols]
        return out


def map_expressions(settings, axes, symbols, derivations, path):
    """``{axis: AxisMaps}`` of ``settings.input_maps`` over the design's ``axes``.

    ``symbols[axis]``: ``{parameter name: sympy Symbol}`` of the axis's banks;
    ``derivations``: ``{name: f(axis, symbols, geometry) -> [(c, p, q), ...]}``
    (``geometry``: ``{constant: exact Rational}``). Every axis's map has the
    same ``(p, q)`` sequence (sorted; a term an axis leaves out has c = 0):
    the C evaluates one term list. A map names every axis; a term with q > 0
    (the other axis's reading) needs exactly two axes."""
    out = {a: AxisMaps({}, {}) for a in axes}
    for reading, spec in settings.input_maps.items():
        where = f"{path} [fdi.input_maps.{reading}]"
        if spec.get("derive"):
            name, geometry = spec["derive"]
            if name not in (derivations or {}):
                known = sorted(derivations or {})
                raise ConfigError(f"{where}.derive: unknown derivation {name!r}; this design knows "
                                  f"{known or 'none (give the terms per axis)'}")
            exact = {k: sp.Rational(repr(float(v))) for k, v in geometry}
            try:
                per_axis = {a: derivations[name](a, symbols[a], exact) for a in axes}
            except (ValueError, TypeError) as exc:
                raise ConfigError(f"{where}: {exc}") from None
        else:
            if sorted(spec["terms"]) != sorted(axes):
                raise ConfigError(f"{where}: gives axes {sorted(spec['terms'])}; the design's axes are "
                                  f"{sorted(axes)}")
            per_axis = {a: [(_expression(c, symbols[a], f"{where}.{a}[{i}][0]"), p, q)
                            for i, (c, p, q) in enumerate(spec["terms"][a])] for a in axes}
        powers = sorted({(p, q) for terms in per_axis.values() for _, p, q in terms})
        if len(powers) > MAX_MAP_TERMS:
            raise ConfigError(f"{where}: {len(powers)} distinct terms over the axes; at most {MAX_MAP_TERMS}")
        if any(q for _, q in powers) and len(axes) != 2:
            raise ConfigError(f"{where}: a term with q > 0 reads the other axis; the design has {len(axes)} axes, "
                              "not 2")
        for axis, terms in per_axis.items():
            coef = {(p, q): c for c, p, q in terms}
            out[axis].terms[reading] = tuple((coef.get(pq, sp.Integer(0)), pq[0], pq[1]) for pq in powers)
        for axis in axes:
            others = [a for a in axes if a != axis]
            if not others:
                continue
            other = others[0]          # this axis's readings feed the other axis's map
            pairs = spec["partner"].get(other, ((reading, 1.0),))
            out[axis].gains[reading] = tuple(
                (r, _expression(g, symbols[axis], f"{where}.partner.{other}.{r}")) for r, g in pairs)
    return out


def _expression(value, symbols, where):
    """A number (exact, from its decimal text) or an expression text in ``symbols``."""
    if isinstance(value, str):
        try:
            return parse_expression(value, symbols, where)
        except ExpressionError as exc:
            raise ConfigError(str(exc)) from None
    return sp.Rational(repr(float(value)))


def map_values(maps, axis, other, outputs, constant):
    """``{reading: (terms, partner)}`` of one axis's chain (the form
    :func:`~codegen.discrete.signal_chain.build_signal_chain` takes), floats:
    the axis's own terms from its program ``outputs`` (or ``constant(expr)``
    for a term that depends on no parameter), its partner gains those the
    *other* axis computes for its readings (``outputs[other]``)."""
    mine = maps[axis]
    out = {}
    for reading, terms in mine.terms.items():
        values = tuple((_value(c, f"{MAP_TERM}:{reading}:{j}", outputs[axis], constant), p, q)
                       for j, (c, p, q) in enumerate(terms))
        gains = maps[other].gains.get(reading, ()) if other is not None else ()
        partner = tuple((r, _value(g, f"{PARTNER_GAIN}:{reading}:{k}", outputs[other], constant))
                        for k, (r, g) in enumerate(gains)) or ((reading, 1.0),)
        out[reading] = (values, partner)
    return out


def _value(expr, name, outputs, constant):
    return float(outputs[name]) if expr.free_symbols else float(constant(expr))


def partner_gain_slots(design):
    """``[(map reading, k)]``: the partner gains the on-target update recomputes
    (parameter-dependent, :func:`codegen.discrete.input_maps.map_expressions`),
    in table order. Each axis's table holds, at these slots, the gains of ITS
    readings in the other axis's input map; a constant gain stays a literal."""
    program = design.axes[0].update
    names = [n for n, _ in program.extras] if program is not None else []
    slots = []
    for n in names:
        kind, reading, k = n.split(":")
        if kind == PARTNER_GAIN:
            slots.append((reading, int(k)))
    return slots
