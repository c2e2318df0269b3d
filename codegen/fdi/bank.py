"""Residual filters and banks of them: the plain data that synthesis hands on.

A residual filter is one row ``r = Q(s) [y; u]`` with a common monic
denominator, ``Q_k(s) = num_k(s) / den(s)``, and its internal form
``r = Rf(s) f`` (``Rf = Q [Gf; 0]``). Coefficients are sympy expressions of
the model's parameters, polynomial coefficients in descending powers of s
(the scipy/python-control convention).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from codegen.fdi.errors import ModelError


@dataclass(frozen=True)
class ResidualFilter:
    """One residual generator ``r = sum_k num_k(s)/den(s) * input_k``.

    Attributes: ``name``; ``model`` (the FDIModel it decouples);
    ``spec`` (target 0/1 signature over ``model.faults``); ``inputs``
    (signal names, ordered [y; u]); ``numerators`` (per input, descending
    coefficient tuples of sympy expressions); ``denominator`` (monic,
    descending); ``fault_numerators`` (per model fault, the numerator of
    ``Rf_j`` over the same denominator); ``order`` (McMillan degree);
    ``method`` (``"exact"``; ``"approximate"``: fault-to-noise gap
    maximised; ``"model-matching"``); ``closed_form`` (True: coefficients
    are expressions of the model's parameters; False: numbers, valid only
    at the parameter values the design was computed at).
    """

    name: str
    model: object
    spec: tuple
    inputs: tuple
    numerators: tuple
    denominator: tuple
    fault_numerators: tuple
    order: int
    s: sp.Symbol = sp.Symbol("s")
    method: str = "exact"
    closed_form: bool = True

    def _row(self, nums):
        den = sp.Poly(self.denominator, self.s).as_expr()
        return sp.Matrix(1, len(nums), [sp.Poly(n, self.s).as_expr() / den for n in nums])

    @property
    def Q(self):
        """1 x (p + mu) sympy row of rational functions in s, inputs [y; u]."""
        return self._row(self.numerators)

    @property
    def Rf(self):
        """1 x mf internal form ``Q [Gf; 0]`` over the model's faults."""
        return self._row(self.fault_numerators)

    @property
    def Rw(self):
        """1 x mw noise internal form ``Q [Gw; 0]`` (the model's noise inputs;
        exact FDI neither decouples nor detects them)."""
        m = self.model
        if not m.mw:
            return sp.zeros(1, 0)
        Qy = self.Q[:, :m.p]
        return (Qy * m.Gw).applyfunc(lambda e: sp.factor(sp.cancel(sp.together(e))))

    @property
    def coefficients(self):
        """Named closed-form coefficients: ``b_<input>_<power>`` and ``a_<power>``."""
        out = {}
        n = len(self.denominator) - 1
        for k, c in enumerate(self.denominator):
            out[f"a_{n - k}"] = c
        for name, num in zip(self.inputs, self.numerators):
            deg = len(num) - 1
            for k, c in enumerate(num):
                if c != 0:
                    out[f"b_{name}_{deg - k}"] = c
        return out

    @property
    def used_inputs(self):
        """Inputs with a nonzero numerator."""
        return tuple(n for n, num in zip(self.inputs, self.numerators) if any(c != 0 for c in num))

    @property
    def unit(self):
        """The residual's unit: that of the first fault of its row with DC gain
        ``Rf_j(0) = 1`` at the configured parameter values (the synthesis scales
        each residual so; a unit constant fault then gives a unit residual), or
        "" when no fault of the row has unit DC gain."""
        subs = self.model.configured_subs()
        den0 = sp.sympify(self.denominator[-1], strict=True).subs(subs)
        for fault, flag, num in zip(self.model.faults, self.spec, self.fault_numerators):
            if flag and den0 != 0:
                gain = complex(sp.sympify(num[-1], strict=True).subs(subs) / den0)
                if abs(gain - 1) <= 1e-9:
                    return fault.unit
        return ""

    def numeric(self, values=None):
        """(numerators, denominator) as float arrays at parameter values
        (dict Symbol/name -> number; default the model's configured values)."""
        subs = self.model.configured_subs()
        if values:
            by_name = {str(k): k for k in self.model.parameters}
            subs.update({by_name.get(str(k), k): v for k, v in values.items()})
        num = [np.array([self._value(c, subs) for c in n]) for n in self.numerators]
        den = np.array([self._value(c, subs) for c in self.denominator])
        return num, den

    def _value(self, coefficient, subs):
        """A coefficient's float value at ``subs``, or :class:`ModelError` when
        the closed form is not finite and real there (it divides by zero)."""
        value = sp.sympify(coefficient, strict=True).subs(subs)
        if value.is_number and value.is_finite and value.is_real:
            return float(value)
        zero = sorted(str(k) for k, v in subs.items() if v == 0 and k in sp.sympify(coefficient, strict=True).free_symbols)
        at = f" ({', '.join(f'{k} = 0' for k in zero)})" if zero else ""
        raise ModelError(f"residual {self.name}: coefficient {coefficient} is not a finite number at the "
                         f"parameter values{at}: the closed-form filter divides by zero there; give other "
                         "parameter values or substitute them in the model")

    def describe(self):
        """Readable multi-line form of r = Q(s)[y; u]."""
        show = (lambda c: c) if self.closed_form else (lambda c: f"{float(c):.10g}")
        poly = lambda cs: " + ".join(
            f"({show(c)})*s^{len(cs) - 1 - k}" if k < len(cs) - 1 else f"({show(c)})"
            for k, c in enumerate(cs) if c != 0).replace("*s^1 ", "*s ") or "0"
        den = poly(self.denominator)
        terms = [f"  + [{poly(num)}] * {name}" for name, num in zip(self.inputs, self.numerators)
                 if any(c != 0 for c in num)]
        how = "" if self.method == "exact" else f", {self.method}" + (
            "" if self.closed_form else ", numeric at the parameter values")
        return (f"{self.name} (order {self.order}, signature {list(self.spec)} over "
                f"{self.model.fault_names}{how}):\n  r = 1/({den}) *\n" + "\n".join(terms))


@dataclass(frozen=True)
class FDIBank:
    """A bank of residual filters (possibly from several models of one plant)."""

    filters: tuple
    name: str = "bank"

    def __iter__(self):
        return iter(self.filters)

    def __len__(self):
        return len(self.filters)

    def __getitem__(self, i):
        return self.filters[i]

    @property
    def inputs(self):
        """Union of the filters' input signal names, in first-seen order."""
        out = []
        for f in self.filters:
            out += [n for n in f.inputs if n not in out]
        return tuple(out)

    @property
    def order(self):
        return sum(f.order for f in self.filters)

    def combine(self, *others, name=None):
        filters = self.filters + tuple(f for b in others for f in b.filters)
        return FDIBank(filters, name or self.name)
