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


def is_hurwitz(coeffs):
    """True iff the polynomial ``coeffs`` (descending powers of s, exact
    rationals: ints, ``Fraction``, sympy or QQ numbers) has every root in the
    open left half-plane, decided exactly by the Routh array: all entries of
    its first column nonzero and of one sign. A root on the imaginary axis
    (``(s + 1)(s^2 + 1)``) gives a zero there and is not Hurwitz, where a
    floating-point root finder may return ``-7.8e-16 +- 1j``."""
    from fractions import Fraction

    c = [Fraction(int(QQ.convert(x).numerator), int(QQ.convert(x).denominator)) for x in coeffs]
    while c and c[0] == 0:
        c = c[1:]
    if not c:
        return False
    if c[0] < 0:
        c = [-x for x in c]
    n = len(c) - 1
    rows = [c[0::2], c[1::2]]
    for _ in range(n - 1):
        top, bottom = rows[-2], rows[-1]
        if not bottom or bottom[0] <= 0:
            return False
        nxt = [(bottom[0] * (top[j + 1] if j + 1 < len(top) else 0)
                - top[0] * (bottom[j + 1] if j + 1 < len(bottom) else 0)) / bottom[0]
               for j in range(max(len(top) - 1, 1))]
        rows.append(nxt)
    return all(r and r[0] > 0 for r in rows[:n + 1])
