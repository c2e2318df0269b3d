"""The canonical coefficient computation: physical parameters -> discrete
residual coefficients, as ONE straight-line sequence of IEEE-754 double
operations that the generator (Python floats) and the target (generated C,
``fdi_<name>_update.c``) both execute, so their float32 tables agree bit for bit.

The one owner of the shipped coefficients: :func:`codegen.discrete.design.design_firmware`
replaces the ``b``, ``a`` of every discretised residual by :func:`canonical_sections`,
and :mod:`codegen.c.update` renders this same program as the on-target update. The
exact-fraction Tustin map (:func:`codegen.discrete.discretize.discretize_filter`)
stays the test oracle (tests/test_update.py).

Per axis, for every residual ``r = sum_k num_k(s)/den(s) x_k`` of the
synthesis (closed-form sympy coefficients of the parameters):

1. the coefficients, common subexpressions eliminated (``sympy.cse``),
   lowered to binary operations ``+ - * /`` and negation in a fixed order
   (sums and products folded left in sympy's argument order, ``x**n`` as
   repeated products, ``x**-n`` as a division, rational constants as
   doubles); parameters outside ``AXIS_PARAMETERS`` (the derivative filter's
   ``w_d``, ``q_d``) are generation-time constants;
2. Tustin, ``s = K (1 - w)/(1 + w)``, ``w = z^-1``: for a degree-n
   polynomial ``sum_j c_j s^j`` times ``(1 + w)^n`` the w-coefficient m is
   ``sum_j c_j K^j T_jm`` with the integers ``T_j = (1 - w)^j (1 + w)^(n-j)``;
   ``K^j`` are double constants; then ``b = B/A_0`` and (CMSIS signs)
   ``a_m = (0 - A_m)/A_0``;
3. each double rounded once to float32.

Constant operands are folded in Python with the same double operation, as a
C compiler folds them. Refusal (the target keeps its old coefficients):
a non-finite parameter or coefficient (or one beyond FLT_MAX), or a residual
pole outside ``|z| < POLE_RADIUS`` (Jury test on the float32 ``a1, a2`` in
double: ``|a2| < r^2`` and ``r |a1| < r^2 - a2``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import sympy as sp

from codegen.config import AXIS_PARAMETERS
from codegen.discrete.discretize import strip_leading_zeros

#: largest accepted pole radius: at T = 1 ms (Tustin) |z| = 0.999 is a
#: continuous decay rate of 1.0 1/s (time constant 1 s); the slowest nominal
#: Fly Safe pole (nozzle mode, 16 1/s) sits at |z| = 0.984
POLE_RADIUS = 0.999
FLT_MAX = float(np.finfo(np.float32).max)
OK, NONFINITE, UNSTABLE = "ok", "nonfinite", "unstable"


@dataclass(frozen=True)
class UpdateProgram:
    """Straight-line double program of one axis.

    ``inputs``: parameter names (the C ``params_t`` fields, in order);
    ``ops``: ``(dest, op, a, b)``, op in ``+ - * / neg``, operands a temp or
    input name (str) or a double constant (float); ``sections``: per residual
    ``(name, inputs, b, a, order)``, ``b`` per input 3 operands, ``a`` 2.
    """

    inputs: tuple
    ops: tuple
    sections: tuple
    constants: tuple  # (symbol name, value) fixed at generation
    K: float = 2000.0  # Tustin constant (1/s)
    extras: tuple = ()  # (name, operand): further parameter-dependent values (input-map terms, partner gains)

    @property
    def n_terms(self):
        return sum(len(s[1]) for s in self.sections)


class TustinConstant(float):
    """A double constant of the Tustin map with its symbolic form (``K``,
    ``K^2``, ``-2 K^2``): the same double, named in the rendered C
    (:mod:`codegen.c.update`). ``K^j`` carry it, and so do the constants
    folded from them."""

    __slots__ = ("symbol",)

    def __new__(cls, value, symbol):
        obj = super().__new__(cls, value)
        obj.symbol = symbol
        return obj

    def __reduce__(self):
        return (TustinConstant, (float(self), self.symbol))

    def __repr__(self):
        return float.__repr__(self)


def _symbol(v):
    """The symbolic form of a constant operand: its symbol, or its number."""
    if isinstance(v, TustinConstant):
        return v.symbol
    return repr(int(v)) if float(v).is_integer() else repr(float(v))


def _folded(op, a, b, value):
    """``value`` = ``a op b`` of two constants, named when one of them is a
    :class:`TustinConstant` (``1 * K^2`` -> ``K^2``, ``K^2 * 2`` -> ``2 K^2``)."""
    if not any(isinstance(v, TustinConstant) for v in (a, b)):
        return value
    if op == "neg":
        sym = _symbol(a)
        return TustinConstant(value, sym[1:] if sym.startswith("-") else f"-{sym}")
    if op == "*":
        named, other = (a, b) if isinstance(a, TustinConstant) else (b, a)
        factor = _symbol(other)
        sym = named.symbol if factor == "1" else (f"-{named.symbol}" if factor == "-1" else f"{factor} {named.symbol}")
        return TustinConstant(value, sym)
    return TustinConstant(value, f"({_symbol(a)}) {op} ({_symbol(b)})")


class _Builder:
    def __init__(self):
        self.ops, self.n, self.seen = [], 0, {}

    def op(self, op, a, b=None):
        if isinstance(a, float) and (b is None or isinstance(b, float)):
            return _folded(op, a, b, _apply(op, a, b))
        if op == "*" and b == 1.0:
            return a
        if op == "*" and a == 1.0 and isinstance(a, float):
            return b
        if op == "/" and b == 1.0 and isinstance(b, float):
            return a
        key = (op, _key(a), _key(b))
        if key not in self.seen:            # value numbering: an identical op is computed once
            self.seen[key] = dest = f"t{self.n}"
            self.n += 1
            self.ops.append((dest, op, a, b))
        return self.seen[key]

    def lower(self, e, names):
        if e.is_Symbol:
            return names[e]
        if e.is_Number:
            return float(e)
        if e.is_Add:
            acc = None
            for t in e.args:
                c, _ = t.as_coeff_Mul()
                neg = c < 0
                v = self.lower(-t if neg else t, names)
                acc = (self.op("neg", v) if neg else v) if acc is None else self.op("-" if neg else "+", acc, v)
            return acc
        if e.is_Mul:
            c, factors = e.as_coeff_mul()
            num = [f for f in factors if not (f.is_Pow and f.exp.is_negative)]
            den = [f.base ** -f.exp for f in factors if f.is_Pow and f.exp.is_negative]
            acc = None
            for f in num:
                v = self.lower(f, names)
                acc = v if acc is None else self.op("*", acc, v)
            c = sp.Rational(c)
            if abs(c.p) != 1:
                acc = float(abs(c.p)) if acc is None else self.op("*", acc, float(abs(c.p)))
            acc = 1.0 if acc is None else acc
            for f in den:
                acc = self.op("/", acc, self.lower(f, names))
            if c.q != 1:
                acc = self.op("/", acc, float(c.q))
            return self.op("neg", acc) if c < 0 else acc
        if e.is_Pow and e.exp.is_Integer:
            n = int(e.exp)
            base = self.lower(e.base, names)
            acc = base
            for _ in range(abs(n) - 1):
                acc = self.op("*", acc, base)
            return self.op("/", 1.0, acc) if n < 0 else acc
        raise ValueError(f"cannot lower {e!r} to + - * /")


def _key(v):
    """An operand as a dict key (0.0 and -0.0 kept apart)."""
    return ("const", v.hex()) if isinstance(v, float) else v


def _apply(op, a, b):
    """One IEEE double operation (Python floats; x/0 as IEEE, not an exception)."""
    if op == "+":
        return a + b
    if op == "-":
        return a - b
    if op == "*":
        return a * b
    if op == "neg":
        return -a
    try:
        return a / b
    except ZeroDivisionError:
        if math.isnan(a) or a == 0.0:
            return math.nan
        return math.copysign(math.inf, a) * math.copysign(1.0, b)


def _bilinear_terms(n, j):
    """Integer coefficients (ascending in w) of (1 - w)^j (1 + w)^(n - j)."""
    p = np.poly1d([1])
    for _ in range(j):
        p = p * np.poly1d([-1, 1])
    for _ in range(n - j):
        p = p * np.poly1d([1, 1])
    out = [int(round(c)) for c in p.coeffs[::-1]]
    return out + [0] * (n + 1 - len(out))


def axis_program(filters, K, extras=()):
    """The :class:`UpdateProgram` of an axis's residual filters (bank order),
    Tustin constant ``K`` (1/s, exact Fraction or float)."""
    filters = list(filters)
    params = {}
    for f in filters:
        params.update({str(sym): (sym, par) for sym, par in f.model.parameters.items()})
    inputs = tuple(n for n in AXIS_PARAMETERS if n in params)
    consts = {sym: par.value for name, (sym, par) in sorted(params.items())
              if name not in inputs and par.value is not None}
    exprs, layout = [], []
    for f in filters:
        keep = [k for k, name in enumerate(f.inputs) if name in f.used_inputs]
        den = strip_leading_zeros([sp.sympify(c, strict=True).subs(consts) for c in f.denominator])
        nums = [strip_leading_zeros([sp.sympify(c, strict=True).subs(consts) for c in f.numerators[k]]) for k in keep]
        layout.append((f.name, tuple(f.inputs[k] for k in keep), len(den), [len(p) for p in nums]))
        exprs += den + [c for p in nums for c in p]
    repl, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("cse"), order="canonical")
    b = _Builder()
    names = {params[n][0]: n for n in inputs}
    for sym, e in repl:
        names[sym] = b.lower(e, names)
    values = [b.lower(e, names) for e in reduced]
    Kd = float(K)
    kpow = [1.0, TustinConstant(Kd, "K"), TustinConstant(Kd * Kd, "K^2")]
    sections, pos = [], 0
    for name, ins, nden, nnum in layout:
        den, pos = values[pos:pos + nden], pos + nden
        order = nden - 1
        polys = []
        for length in nnum:
            polys.append(values[pos:pos + length])
            pos += length
        A = _tustin(b, den, order, kpow)
        a0 = A[0]
        bs = []
        for p in polys:
            B = _tustin(b, p, order, kpow)
            bs.append(tuple(b.op("/", c, a0) for c in B) + (0.0,) * (2 - order))
        # CMSIS sign: (0 - A_m)/A_0 = -(A_m/A_0) exactly, but +0.0 (not -0.0) when A_m = 0
        a = tuple(b.op("/", b.op("-", 0.0, c), a0) for c in A[1:]) + (0.0,) * (2 - order)
        sections.append((name, ins, tuple(bs), a, order))
    lowered = []
    for name, e in extras:                # after the residuals: their operations stay as they were
        e = sp.sympify(e, strict=True).subs(consts)
        missing = sorted(str(s) for s in e.free_symbols if s not in names)
        if missing:
            raise ValueError(f"{name}: {missing} are not parameters of the axis's residual filters")
        lowered.append((name, b.lower(e, names)))
    return UpdateProgram(inputs, tuple(b.ops), tuple(sections),
                         tuple((str(s), float(v)) for s, v in consts.items()), Kd, tuple(lowered))


def constant_value(e):
    """The double value of a parameter-free expression by the program's own
    lowering (rationals as doubles, operations folded in IEEE double)."""
    value = _Builder().lower(sp.sympify(e, strict=True), {})
    if not isinstance(value, float):
        raise ValueError(f"{e} depends on a parameter")
    return value


def _tustin(b, coeffs, n, kpow):
    """Operands of the w-ascending Tustin image of a descending polynomial (times (1+w)^n)."""
    deg = len(coeffs) - 1
    out = []
    for m in range(n + 1):
        acc = None
        for i, c in enumerate(coeffs):
            j = deg - i
            t = _bilinear_terms(n, j)[m]
            if t == 0 or (isinstance(c, float) and c == 0.0):
                continue
            v = b.op("*", c, kpow[j])
            if abs(t) != 1:
                v = b.op("*", v, float(abs(t)))
            if acc is None:
                acc = b.op("neg", v) if t < 0 else v
            else:
                acc = b.op("-" if t < 0 else "+", acc, v)
        out.append(0.0 if acc is None else acc)
    return out


def _environment(program, values):
    """Every temporary of ``program`` run at ``values`` ({name: float})."""
    env = {n: float(values[n]) for n in program.inputs}
    for dest, op, x, y in program.ops:
        env[dest] = _apply(op, env[x] if isinstance(x, str) else x,
                           None if y is None else (env[y] if isinstance(y, str) else y))
    return env


def execute(program, values):
    """Execute ``program`` at ``values`` ({name: float}): {residual: (b, a)} doubles."""
    env = _environment(program, values)
    get = lambda v: env[v] if isinstance(v, str) else v
    return {name: (tuple(tuple(get(v) for v in row) for row in bs), tuple(get(v) for v in a))
            for name, _, bs, a, _ in program.sections}


def execute_extras(program, values):
    """``{name: double}`` of the program's extras at ``values`` ({name: float})."""
    env = _environment(program, values)
    return {name: env[v] if isinstance(v, str) else v for name, v in program.extras}


def extras_values(extras, values):
    """``{name: double}`` of ``extras`` (``[(name, expression)]``) at ``values``
    ({parameter name: float}), by the program's lowering, without a program of
    residuals (a design that has no on-target update)."""
    b = _Builder()
    names = {sym: str(sym) for _, e in extras for sym in sp.sympify(e, strict=True).free_symbols}
    lowered = tuple((n, b.lower(sp.sympify(e, strict=True), names)) for n, e in extras)
    program = UpdateProgram(tuple(sorted(set(names.values()))), tuple(b.ops), (), (), 0.0, lowered)
    return execute_extras(program, values)


def float32_table(program, values):
    """``(term_b (n_terms, 3), res_a (n_res, 2), verdict)`` as the C update
    computes them (float32), verdict OK, NONFINITE or UNSTABLE."""
    out = execute(program, values)
    doubles = ([v for b, a in out.values() for row in b for v in row] + [v for _, a in out.values() for v in a]
               + list(execute_extras(program, values).values()))
    if not all(math.isfinite(float(values[n])) for n in program.inputs):
        return None, None, NONFINITE
    if not all(math.isfinite(v) and abs(v) <= FLT_MAX for v in doubles):
        return None, None, NONFINITE
    term_b = np.array([row for b, _ in out.values() for row in b], np.float32)
    res_a = np.array([a for _, a in out.values()], np.float32)
    return term_b, res_a, (OK if all(stable(a1, a2) for a1, a2 in res_a.tolist()) else UNSTABLE)


def stable(a1, a2, radius=POLE_RADIUS):
    """Both roots of ``z^2 - a1 z - a2`` (CMSIS signs) inside ``|z| < radius``."""
    r2 = radius * radius
    return abs(a2) < r2 and abs(a1) * radius < r2 - a2


def model_values(filters):
    """``{parameter name: float}`` of the filters' models' configured values."""
    values = {}
    for f in filters:
        values.update({str(s): float(p.value) for s, p in f.model.parameters.items() if p.value is not None})
    return values


def program_values(filters, program):
    """``((name, value), ...)`` of the program's inputs at the models' configured values."""
    if program is None:
        return ()
    values = model_values(filters)
    return tuple((n, values[n]) for n in program.inputs)


def canonical_sections(filters, sections, program):
    """``sections`` (from :func:`codegen.discrete.discretize.discretize_filter`) with
    their ``b``, ``a`` replaced by the program run at the models' values."""
    out = execute(program, model_values(filters))
    return tuple(replace(s, b=out[s.name][0], a=out[s.name][1]) for s in sections)
