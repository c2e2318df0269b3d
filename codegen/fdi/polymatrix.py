"""Polynomial matrices over an exact domain.

A rational transfer matrix is held as ``G(s) = N(s) / den(s)`` with a scalar
common denominator ``den`` and a polynomial matrix ``N(s) = sum_k N_k s^k``.
Coefficients live in an exact sympy domain: ``QQ`` for numeric models, the
field of rational functions ``QQ(p1, ..., pn)`` of the physical parameters
for symbolic ones. Nothing here rounds.
"""
from __future__ import annotations

from dataclasses import dataclass

from sympy.polys.domains import QQ
from sympy.polys.matrices import DomainMatrix


def parameter_domain(symbols):
    """Exact coefficient domain: QQ, or the rational function field QQ(symbols)."""
    symbols = tuple(symbols)
    return QQ.frac_field(*symbols) if symbols else QQ


def evaluate_element(domain, element, values):
    """Value in QQ of a domain element at the parameter values (a tuple in
    the order of the domain's symbols)."""
    if domain == QQ:
        return element
    num = domain.numer(element)(*values) if values else domain.numer(element)
    den = domain.denom(element)(*values) if values else domain.denom(element)
    if den == 0:
        raise ZeroDivisionError("a coefficient's denominator vanishes at the parameter values")
    return QQ.convert(num) / QQ.convert(den)


@dataclass(frozen=True)
class PolynomialMatrix:
    """``W(s) = sum_k coeffs[k] s^k``; every coefficient a DomainMatrix of one shape."""

    coeffs: tuple  # of DomainMatrix, ascending powers of s
    domain: object

    @property
    def shape(self):
        return self.coeffs[0].shape

    @property
    def degree(self):
        return len(self.coeffs) - 1


def matrix_at_values(M, values):
    """A DomainMatrix over QQ: ``M`` with the parameters set to ``values``."""
    if M.domain == QQ:
        return M
    rows = [[evaluate_element(M.domain, e, values) for e in row] for row in M.to_list()]
    return DomainMatrix(rows, M.shape, QQ)


def poly_degree(coeffs, zero):
    """Degree of an ascending coefficient list (-1 for the zero polynomial)."""
    for k in range(len(coeffs) - 1, -1, -1):
        if coeffs[k] != zero:
            return k
    return -1
