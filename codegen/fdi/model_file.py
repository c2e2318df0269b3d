"""Synthesis models written as TOML files (the format of ``docs/model-format.md``).

A model file names the signals of ``y = Gu u + Gd d + Gf f`` by role and
writes the plant as linear equations over them, either

* a *state-space* model: a ``[states]`` table, each state with its
  derivative ``x_i' = sum_j a_ij x_j + sum_k b_ik w_k`` (or, for an
  algebraic variable, an ``algebraic`` equation ``0 = sum_j a_ij x_j +
  sum_k b_ik w_k``: a descriptor model, ``E`` diagonal with 0 there) and
  each output with ``y_i = sum_j c_ij x_j + sum_k d_ik w_k`` (``w`` =
  controls, disturbances, faults), giving :meth:`FDIModel.from_ss`; or
* a *transfer-function* model: no ``[states]``; each output equation is
  ``y_i = sum_k G_ik(s) w_k`` with ``G_ik`` rational in ``s`` (proper for
  noise inputs; improper allowed otherwise), giving :meth:`FDIModel.from_tf`.

Coefficients are rational functions of the declared parameters (and of
``s`` in a transfer-function model). Expressions are read by the checked
grammar of :mod:`codegen.fdi.expressions` (numbers, declared names,
``+ - * / ^``, parentheses, integer exponents, bounded size and degree), so
no other code is evaluated and no text makes the algebra grow without bound.
Every problem raises :class:`ModelError` naming the file and the field.
"""
from __future__ import annotations

import keyword
import math
import re
from pathlib import Path

import sympy as sp

from codegen.config import MAGNITUDE_RANGE, finite_number, read_toml
from codegen.fdi import expressions
from codegen.fdi.expressions import suggest as _suggest
from codegen.fdi.model import FDIModel, ModelError, Parameter, Signal

__all__ = ["load_model_file", "parse_model"]

#: the Laplace variable of transfer-function models and ``source_tf``
LAPLACE = "s"
#: the field of a state that is an algebraic variable: ``0 = <expression>``
ALGEBRAIC = "algebraic"
DERIVATIVE = "derivative"
#: largest model file read (a model of hundreds of states is far smaller)
MAX_FILE_BYTES = 1 << 20

#: signal tables in file order: table name -> role word used in messages
SIGNAL_TABLES = {"states": "state", "controls": "control", "disturbances": "disturbance",
                 "faults": "fault", "noise": "noise input", "outputs": "output"}
TOP_LEVEL = ("model", "parameters", *SIGNAL_TABLES)

_FIELDS = {
    "model": {"name", "description"},
    "parameters": {"value", "unit", "description"},
    "states": {"unit", "description", "derivative", "algebraic"},
    "controls": {"unit", "description"},
    "disturbances": {"unit", "description"},
    "faults": {"unit", "description"},
    "noise": {"unit", "description"},
    "outputs": {"unit", "description", "equation", "source", "source_tf"},
}

_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")


# ------------------------------------------------------------------ entry points
def load_model_file(path) -> FDIModel:
    """Read a model file (TOML) and build its :class:`FDIModel`.

    Raises :class:`ModelError` (a ``ValueError``) whose message starts with
    the file name and names the offending table and field.
    """
    path = Path(path)
    data = read_toml(path, "model", ModelError, MAX_FILE_BYTES)
    return parse_model(data, str(path))


def parse_model(data: dict, where: str = "<model>") -> FDIModel:
    """Build an :class:`FDIModel` from the parsed TOML tables of a model file.

    ``data`` is what :func:`tomllib.load` returns; ``where`` prefixes every
    error message (normally the file name).
    """
    if not isinstance(data, dict):
        raise ModelError(f"{where}: a model is a table of tables, got {type(data).__name__}")
    unknown = [k for k in data if k not in TOP_LEVEL]
    if unknown:
        raise ModelError(f"{where}: unknown table [{unknown[0]}]{_suggest(unknown[0], TOP_LEVEL)}; "
                         f"a model file has {', '.join(f'[{t}]' for t in TOP_LEVEL)}")
    head = _required_table(data, "model", where)
    _check_fields(head, "model", f"{where} [model]")
    name = _name_field(head, where)
    description = _text(head, "description", f"{where} [model]")

    signals = {table: _signal_entries(data, table, where) for table in SIGNAL_TABLES}
    kind = "state-space" if "states" in data else "transfer-function"
    if kind == "state-space" and not signals["states"]:
        raise ModelError(f"{where} [states]: empty; omit [states] for a transfer-function "
                         f"(or static) model")
    for table in ("outputs", "faults"):
        if not signals[table]:
            raise ModelError(f"{where}: missing [{table}]: a model needs at least one "
                             f"{SIGNAL_TABLES[table]}")
    _check_unique(signals, where)
    params = _parameters(data.get("parameters", {}), signals, where)
    symbols = {n: p.symbol for n, p in params.items()}

    sig = {table: {n: sp.Symbol(n) for n in entries} for table, entries in signals.items()}
    inputs = {**sig["controls"], **sig["disturbances"], **sig["faults"], **sig["noise"]}
    s = sp.Symbol(LAPLACE)
    build = _state_space if kind == "state-space" else _transfer_function
    values = {p.symbol: p.value for p in params.values() if p.value is not None}
    blocks = build(signals, sig, inputs, symbols, s, where, values)
    _check_faults_used(blocks, signals, where)

    names = [n for entries in signals.values() for n in entries]
    named = {table: [_signal(n, e, table, symbols, s, where, names) for n, e in entries.items()]
             for table, entries in signals.items()}
    common = dict(name=name, description=description, outputs=named["outputs"],
                  controls=named["controls"], disturbances=named["disturbances"],
                  faults=named["faults"], noise=named["noise"] or None,
                  parameters={p.symbol: p for p in params.values()})
    try:
        if kind == "state-space":
            A, (Bu, Bd, Bf, Bw), C, (Du, Dd, Df, Dw) = blocks
            algebraic = [ALGEBRAIC in e for e in signals["states"].values()]
            E = sp.diag(*[0 if a else 1 for a in algebraic]) if any(algebraic) else None
            return FDIModel.from_ss(A, _or_none(Bu), _or_none(Bd), Bf, C, _or_none(Du),
                                    _or_none(Dd), Df, states=named["states"], s=s,
                                    Bw=_or_none(Bw), Dw=_or_none(Dw), E=E, **common)
        Gu, Gd, Gf, Gw = blocks
        return FDIModel.from_tf(_or_none(Gu), _or_none(Gd), Gf, s, Gw=_or_none(Gw), **common)
    except ModelError as exc:
        raise ModelError(f"{where}: {exc}") from None


# ------------------------------------------------------------------ the two kinds
def _state_space(signals, sig, inputs, symbols, s, where, values):
    """(A, (Bu, Bd, Bf, Bw), C, (Du, Dd, Df, Dw)) from the derivatives and output equations."""
    states = sig["states"]
    scope = {**symbols, **states, **inputs}
    columns = list(states.values()) + list(inputs.values())
    hint = (f"'{LAPLACE}' is the Laplace variable, usable only in a transfer-function model "
            f"(one without [states]); write the dynamics as state derivatives")
    rows = []
    for table, field in (("states", "derivative"), ("outputs", "equation")):
        block = []
        for name, entry in signals[table].items():
            if table == "states":
                field = _state_field(entry, f"{where} [states.{name}]")
            loc = f"{where} [{table}.{name}].{field}"
            expr = _expression(entry, field, scope, loc, signals, {LAPLACE: hint})
            block.append(_nonsingular(_linear_coefficients(expr, columns, loc, states=True), columns,
                                      values, loc))
        rows.append(sp.Matrix(block) if block else sp.zeros(0, len(columns)))
    n = len(states)
    derivs, outs = rows
    return (derivs[:, :n], _split_inputs(derivs[:, n:], signals), outs[:, :n],
            _split_inputs(outs[:, n:], signals))


def _state_field(entry, where):
    """'derivative' (``x' = ...``) or 'algebraic' (``0 = ...``): exactly one per state."""
    if DERIVATIVE in entry and ALGEBRAIC in entry:
        raise ModelError(f"{where}: both 'derivative' and 'algebraic'; a state is either "
                         f"differential (x' = derivative) or algebraic (0 = algebraic)")
    return ALGEBRAIC if ALGEBRAIC in entry else DERIVATIVE


def _transfer_function(signals, sig, inputs, symbols, s, where, values):
    """(Gu, Gd, Gf, Gw): the coefficient of each input in each output equation."""
    scope = {**symbols, **inputs, LAPLACE: s}
    columns = list(inputs.values())
    block = []
    for name, entry in signals["outputs"].items():
        loc = f"{where} [outputs.{name}].equation"
        expr = _expression(entry, "equation", scope, loc, signals, {})
        coeffs = _nonsingular(_linear_coefficients(expr, columns, loc, states=False), columns, values, loc)
        for sym, g in zip(columns, coeffs):
            if str(sym) in signals["noise"]:
                _check_proper(g, s, f"{loc}: the transfer function from noise input '{sym}', {g},")
        block.append(coeffs)
    return _split_inputs(sp.Matrix(block), signals)


def _split_inputs(M, signals):
    """The coefficient columns split as (controls, disturbances, faults, noise)."""
    mu, md, mf = (len(signals[t]) for t in ("controls", "disturbances", "faults"))
    return M[:, :mu], M[:, mu:mu + md], M[:, mu + md:mu + md + mf], M[:, mu + md + mf:]


def _or_none(M):
    return None if M.shape[1] == 0 else M


# ------------------------------------------------------------------ expressions
def parse_expression(text, scope, where, hints=None):
    """A sympy expression from ``text`` using only the names in ``scope``, by
    the checked grammar of :mod:`codegen.fdi.expressions`; :class:`ModelError`
    naming ``where`` otherwise."""
    return expressions.parse_expression(text, scope, where, hints, error=ModelError)


def _linear_coefficients(expr, columns, where, *, states):
    """Coefficients of ``expr`` in the signals ``columns``; it must be exactly
    ``sum_k c_k w_k`` with each ``c_k`` free of signals and no constant term."""
    signals = set(columns)
    coeffs = []
    for w in columns:
        c = sp.cancel(sp.together(sp.diff(expr, w)))
        bad = sorted(c.free_symbols & signals, key=str)
        if bad:
            if w in bad:
                why = f"'{w}' enters nonlinearly (squared, or in a denominator)"
            else:
                why = f"'{w}' multiplies '{bad[0]}' (a product of two signals)"
            signals_word = "states and inputs" if states else "inputs"
            raise ModelError(f"{where}: not linear in the {signals_word}: {why}")
        coeffs.append(c)
    rest = sp.cancel(sp.together(expr - sum((c * w for c, w in zip(coeffs, columns)),
                                            sp.Integer(0))))
    if rest != 0:
        raise ModelError(f"{where}: constant term {rest} (not multiplying any state or input); "
                         f"the model is linear, so model an offset as a disturbance or fault")
    return coeffs


def _nonsingular(coeffs, columns, values, where):
    """``coeffs`` unchanged, unless a coefficient's denominator vanishes at
    the parameter ``values`` {symbol: number} (e.g. ``K_p/L_m`` at ``L_m = 0``)."""
    for c, w in zip(coeffs, columns):
        den = sp.denom(c)
        if den.free_symbols and den.free_symbols <= set(values) | {sp.Symbol(LAPLACE)} \
                and sp.expand(den.subs(values)) == 0:
            zero = sorted(str(p) for p in den.free_symbols if p in values and values[p] == 0)
            raise ModelError(f"{where}: the coefficient of '{w}', {c}, divides by zero at the parameter "
                             f"values ({', '.join(f'{p} = 0' for p in zero) or 'its denominator vanishes'})")
    return coeffs


def _check_proper(g, s, what):
    num, den = sp.fraction(sp.cancel(sp.together(g)))
    if sp.degree(num, s) > sp.degree(den, s):
        raise ModelError(f"{what} is improper in {s} (numerator degree {sp.degree(num, s)} "
                         f"> denominator degree {sp.degree(den, s)})")


def _expression(entry, field, scope, where, signals, hints):
    if field not in entry:
        what = "derivative" if field == "derivative" else "equation"
        raise ModelError(f"{where}: missing; every {'state' if what == 'derivative' else 'output'} "
                         f"needs its {what}" + (" (or, for an algebraic variable, 'algebraic')"
                                                if what == "derivative" else ""))
    outputs_only = {n: f"'{n}' is an output; expressions may use only parameters, states "
                       f"and inputs" for n in signals["outputs"] if n not in scope}
    return parse_expression(entry[field], scope, where, {**outputs_only, **hints})


# ------------------------------------------------------------------ tables and fields
def _required_table(data, key, where):
    if key not in data:
        raise ModelError(f"{where}: missing [{key}]")
    if not isinstance(data[key], dict):
        raise ModelError(f"{where}: '{key}' must be a table [{key}], got {_describe(data[key])}")
    return data[key]


def _check_fields(table, kind, where):
    allowed = _FIELDS[kind]
    for key in table:
        if key not in allowed:
            raise ModelError(f"{where}: unknown field '{key}'{_suggest(key, allowed)}; "
                             f"allowed: {', '.join(sorted(allowed))}")


def _text(table, key, where, default=""):
    val = table.get(key, default)
    if not isinstance(val, str):
        raise ModelError(f"{where}.{key}: expected a string, got {_describe(val)}")
    return val


def _name_field(head, where):
    if "name" not in head:
        raise ModelError(f"{where} [model].name: missing")
    name = _text(head, "name", f"{where} [model]")
    if not _NAME.match(name):
        raise ModelError(f"{where} [model].name: {name!r} is not a name (letters, digits, "
                         f"'_', starting with a letter)")
    return name


def _check_name(name, where):
    if not _NAME.match(name) or keyword.iskeyword(name):
        raise ModelError(f"{where}: {name!r} is not a usable name (letters, digits and '_', "
                         f"starting with a letter, not a Python keyword)")
    if name == LAPLACE:
        raise ModelError(f"{where}: '{LAPLACE}' is reserved for the Laplace variable")


def _signal_entries(data, table, where):
    if table not in data:
        return {}
    entries = data[table]
    if not isinstance(entries, dict):
        raise ModelError(f"{where}: '{table}' must be a table [{table}], got {_describe(entries)}")
    for name, entry in entries.items():
        loc = f"{where} [{table}.{name}]"
        _check_name(name, loc)
        if not isinstance(entry, dict):
            example = {"states": '{ unit = "rad", derivative = "..." }',
                       "outputs": '{ unit = "rad", equation = "..." }'}.get(table, '{ unit = "A" }')
            raise ModelError(f"{loc}: expected a table like {name} = {example}, "
                             f"got {_describe(entry)}")
        _check_fields(entry, table, loc)
        for key in ("unit", "description"):
            _text(entry, key, loc)
    return entries


def _check_unique(signals, where):
    """A name has one role. An output may share a state's name (it measures it)."""
    seen = {}
    for table, entries in signals.items():
        for name in entries:
            other = seen.get(name)
            if other is not None and {other, table} != {"states", "outputs"}:
                raise ModelError(f"{where} [{table}.{name}]: '{name}' is already declared in "
                                 f"[{other}]; a name has one role")
            seen.setdefault(name, table)


def _parameters(table, signals, where):
    if not isinstance(table, dict):
        raise ModelError(f"{where}: 'parameters' must be a table [parameters], "
                         f"got {_describe(table)}")
    declared = {n: t for t, entries in signals.items() for n in entries}
    out = {}
    for name, spec in table.items():
        _check_name(name, f"{where} [parameters].{name}")
        if name in declared:
            raise ModelError(f"{where} [parameters].{name}: '{name}' is also declared in "
                             f"[{declared[name]}]; a parameter may not shadow a signal name")
        unit, description = "-", ""
        if isinstance(spec, dict):
            loc = f"{where} [parameters.{name}]"
            _check_fields(spec, "parameters", loc)
            unit, description = _text(spec, "unit", loc, "-"), _text(spec, "description", loc)
            value = _number(spec["value"], f"{loc}.value") if "value" in spec else None
        else:
            value = _number(spec, f"{where} [parameters].{name}")
        positive = value is None or value > 0
        symbol = sp.Symbol(name, positive=True) if positive else sp.Symbol(name)
        out[name] = Parameter(symbol, value, unit, description)
    return out


def _number(value, where):
    """The exact rational of a TOML number (floats by their decimal text)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ModelError(f"{where}: {_describe(value)} is not a number")
    if not math.isfinite(value):
        raise ModelError(f"{where}: {value!r} is not a finite number")
    finite_number(value, where, magnitude=MAGNITUDE_RANGE, error=lambda k, why: ModelError(f"{k}: {why}"))
    return sp.Integer(value) if isinstance(value, int) else sp.Rational(repr(value))


def _signal(name, entry, table, symbols, s, where, signal_names=()):
    unit = _text(entry, "unit", "", "-") or "-"
    description = _text(entry, "description", "")
    if table != "outputs":
        return Signal(name, unit, description)
    loc = f"{where} [outputs.{name}]"
    source = entry.get("source")
    if source is not None:
        if not isinstance(source, str):
            raise ModelError(f"{loc}.source: expected a sensor name, got {_describe(source)}")
        _check_name(source, f"{loc}.source")
    source_tf = sp.Integer(1)
    if "source_tf" in entry:
        if source is None:
            raise ModelError(f"{loc}.source_tf: given without 'source' (the sensor it filters)")
        source_tf = parse_expression(entry["source_tf"], {**symbols, LAPLACE: s},
                                     f"{loc}.source_tf",
                                     {n: f"'{n}' is a signal; source_tf is a transfer function "
                                         f"of '{LAPLACE}' and the parameters only"
                                      for n in signal_names})
        _check_proper(source_tf, s, f"{loc}.source_tf: {source_tf}")
    return Signal(name, unit, description, source, source_tf)


def _check_faults_used(blocks, signals, where):
    """Every fault must enter some derivative or output equation."""
    if len(blocks) == 4 and isinstance(blocks[1], tuple):
        _, (_, _, Bf, _), _, (_, _, Df, _) = blocks
        cols = Bf.col_join(Df)
    else:
        cols = blocks[2]
    for j, name in enumerate(signals["faults"]):
        if all(e == 0 for e in cols[:, j]):
            raise ModelError(f"{where} [faults.{name}]: the fault enters no derivative or "
                             f"output equation")


def _describe(value):
    kind = {bool: "a boolean", str: "a string", list: "an array", dict: "a table",
            int: "a number", float: "a number"}.get(type(value), type(value).__name__)
    return f"{kind} ({value!r})" if not isinstance(value, dict) else kind
