"""The one checked grammar for expressions that come from text: model files,
the CLI's ``--reference``, strings given to the model constructors.

An expression is numbers, names from a given scope, ``+ - * / ^ **``,
parentheses and integer exponents; anything else (calls, attributes,
subscripts, comparisons, strings) is refused before sympy sees the text, so
no code is evaluated (``sympy.sympify`` of a string is ``eval``). Decimal
numbers become the rationals they spell (0.1 is 1/10).

Size is bounded before any algebra: at most :data:`MAX_EXPRESSION_CHARS`
characters, :data:`MAX_DEPTH` levels of nesting, and a combined polynomial
degree (``((s+1)^9)^9`` is degree 81) of at most :data:`MAX_DEGREE`, so a
model text cannot make the symbolic work grow without bound.
"""
from __future__ import annotations

import ast
import difflib
import math

import sympy as sp
from sympy.parsing.sympy_parser import auto_number, parse_expr, rationalize

#: largest combined degree of an expression (and so of a model's order from one entry)
MAX_DEGREE = 64
#: longest expression text
MAX_EXPRESSION_CHARS = 10_000
#: deepest nesting of operators and parentheses
MAX_DEPTH = 100

_PARSE_GLOBALS = {"__builtins__": {}, "Integer": sp.Integer, "Float": sp.Float, "Rational": sp.Rational}
_ALLOWED_NODES = (ast.Expression, ast.BinOp, ast.UnaryOp, ast.Constant, ast.Name, ast.Load,
                  ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow, ast.UAdd, ast.USub)


class ExpressionError(ValueError):
    """An expression text outside the grammar or its size bounds; the message names where."""


def parse_expression(text, scope, where, hints=None, error=ExpressionError):
    """A sympy expression from ``text`` using only the names in ``scope``
    (``{name: sympy object}``); ``scope=None`` makes every name a Symbol.

    ``hints`` maps a name that is not in scope to an explanation; ``error``
    is the exception class raised (its message starts with ``where``).
    """
    if not isinstance(text, str):
        raise error(f"{where}: expected a string expression, got {type(text).__name__} ({text!r})")
    code = text.strip().replace("^", "**")
    if not code:
        raise error(f"{where}: empty expression")
    if len(code) > MAX_EXPRESSION_CHARS:
        raise error(f"{where}: expression of {len(code)} characters exceeds the limit {MAX_EXPRESSION_CHARS} "
                    "(model size)")
    if _nesting(code) > MAX_DEPTH:
        raise error(f"{where}: expression nested more than {MAX_DEPTH} levels deep (model size)")
    try:
        tree = ast.parse(code, mode="eval")
    except SyntaxError as exc:
        raise error(f"{where}: cannot parse {text!r} ({exc.msg}; write products with '*')") from None
    except (RecursionError, MemoryError):
        raise error(f"{where}: expression nested too deeply to read (model size)") from None
    names = {}
    for node in ast.walk(tree):
        _check_node(node, scope, where, hints or {}, error)
        if isinstance(node, ast.Name):
            names[node.id] = scope[node.id] if scope is not None else sp.Symbol(node.id)
    degree = _degree(tree.body)
    if degree > MAX_DEGREE:
        raise error(f"{where}: {text!r} has combined degree {degree}, above the limit {MAX_DEGREE} (model size)")
    try:
        expr = parse_expr(code, local_dict=names, global_dict=dict(_PARSE_GLOBALS),
                          transformations=(auto_number, rationalize))
    except ZeroDivisionError:
        raise error(f"{where}: {text!r} divides by zero") from None
    except Exception as exc:  # parse_expr raises many types; the grammar check makes this rare
        raise error(f"{where}: cannot read {text!r} ({exc})") from None
    expr = sp.sympify(expr, strict=True)     # a sympy object already: no text is parsed here
    if expr.has(sp.zoo, sp.oo, -sp.oo, sp.nan):
        raise error(f"{where}: {text!r} divides by zero")
    return expr


def _nesting(code):
    """Upper bound of the operator/parenthesis nesting depth, without parsing:
    open parentheses plus the longest run of prefix signs."""
    depth = best = run = 0
    for ch in code:
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
        if ch in "+-":
            run += 1
        elif not ch.isspace():
            run = 0
        best = max(best, depth + run)
    return best


def _degree(node):
    """Upper bound of the total polynomial degree of an expression tree
    (numerator and denominator counted together: ``1/(s+1)^3`` is 3)."""
    if isinstance(node, ast.Name):
        return 1
    if isinstance(node, ast.Constant):
        return 0
    if isinstance(node, ast.UnaryOp):
        return _degree(node.operand)
    if isinstance(node, ast.BinOp):
        if isinstance(node.op, ast.Pow):
            exponent = node.right.operand if isinstance(node.right, ast.UnaryOp) else node.right
            return _degree(node.left) * abs(int(exponent.value))
        if isinstance(node.op, (ast.Add, ast.Sub)):
            return max(_degree(node.left), _degree(node.right))
        return _degree(node.left) + _degree(node.right)
    return 0


def _check_node(node, scope, where, hints, error):
    if isinstance(node, ast.Name):
        if scope is not None and node.id not in scope:
            raise error(f"{where}: {hints.get(node.id) or unknown_name(node.id, scope)}")
        return
    if isinstance(node, ast.Constant):
        if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
            raise error(f"{where}: {node.value!r} is not allowed in an expression (numbers and declared names only)")
        if not math.isfinite(node.value):
            raise error(f"{where}: {ast.unparse(node)} is not a finite number")
        return
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow):
        exponent = node.right
        if isinstance(exponent, ast.UnaryOp) and isinstance(exponent.op, (ast.USub, ast.UAdd)):
            exponent = exponent.operand
        if not (isinstance(exponent, ast.Constant) and type(exponent.value) is int):
            raise error(f"{where}: exponent in {ast.unparse(node)!r} must be an integer number "
                        "(coefficients are rational functions of the parameters)")
        if abs(exponent.value) > MAX_DEGREE:
            raise error(f"{where}: exponent {exponent.value} in {ast.unparse(node)!r} exceeds the limit "
                        f"{MAX_DEGREE} (model size)")
        return
    if isinstance(node, ast.Call):
        raise error(f"{where}: function {ast.unparse(node.func)}() is not allowed: equations are linear in "
                    "the signals, with coefficients rational in the parameters")
    if not isinstance(node, _ALLOWED_NODES):
        raise error(f"{where}: {ast.unparse(node)!r} is not allowed: use numbers, declared names, "
                    "+ - * / ^ and parentheses")


def unknown_name(name, scope):
    return f"unknown name '{name}'{suggest(name, scope)}"


def suggest(name, choices):
    close = difflib.get_close_matches(name, list(choices), n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""


def checked_entries(value, where="value", error=ExpressionError):
    """``value`` (a number, sympy object, or nested lists/tuples/arrays of
    them) with every string read by :func:`parse_expression` (names become
    symbols): what ``sympy.Matrix`` may then be given without evaluating text."""
    if isinstance(value, str):
        return parse_expression(value, None, where, error=error)
    if isinstance(value, (list, tuple)):
        return [checked_entries(v, where, error) for v in value]
    if hasattr(value, "dtype") and getattr(value.dtype, "kind", "") in "OUS":
        return [checked_entries(v, where, error) for v in value.tolist()]
    return value
