"""Polynomial matrices over an exact domain, and their left kernels.

A rational transfer matrix is held as ``G(s) = N(s) / den(s)`` with a scalar
common denominator ``den`` and a polynomial matrix ``N(s) = sum_k N_k s^k``.
Coefficients live in an exact sympy domain: ``QQ`` for numeric models, the
field of rational functions ``QQ(p1, ..., pn)`` of the physical parameters
for symbolic ones. Nothing here rounds.

The left kernel of a polynomial matrix ``W(s)`` (r x c) restricted to vectors
of degree <= delta is the left kernel of the block Toeplitz (Sylvester)
matrix

    T_delta = [[W_0, W_1, ..., W_w, 0, ..., 0],
               [0,   W_0, ..., W_w, ..., 0  ],
               ...                            ]   (r(delta+1) x c(delta+w+1))

since ``v(s) W(s) = sum_t s^t sum_{i+k=t} v_i W_k``.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import reduce

import sympy as sp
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

    def at_values(self, values):
        """The same matrix over QQ with the parameters set to ``values``."""
        if self.domain == QQ:
            return self
        mats = []
        for c in self.coeffs:
            rows = [[evaluate_element(self.domain, e, values) for e in row] for row in c.to_list()]
            mats.append(DomainMatrix(rows, c.shape, QQ))
        return PolynomialMatrix(tuple(mats), QQ)


def block_polynomial(blocks, row_sizes, col_sizes, domain):
    """Assemble a polynomial matrix from a grid of blocks.

    ``blocks[i][j]`` is None (zero block) or a list of DomainMatrix
    coefficients (ascending powers) of shape (row_sizes[i], col_sizes[j]).
    """
    degree = max((len(b) for row in blocks for b in row if b is not None), default=1) - 1
    rows, cols = sum(row_sizes), sum(col_sizes)
    coeffs = []
    for k in range(degree + 1):
        grid = []
        for i, row in enumerate(blocks):
            line = []
            for j, b in enumerate(row):
                if b is None or k >= len(b):
                    line.append(DomainMatrix.zeros((row_sizes[i], col_sizes[j]), domain))
                else:
                    line.append(b[k])
            grid.append(line)
        coeffs.append(_hstack_vstack(grid, row_sizes, col_sizes, domain))
    assert all(c.shape == (rows, cols) for c in coeffs)
    return PolynomialMatrix(tuple(coeffs), domain)


def _hstack_vstack(grid, row_sizes, col_sizes, domain):
    entries = [[domain.zero] * sum(col_sizes) for _ in range(sum(row_sizes))]
    r0 = 0
    for i, line in enumerate(grid):
        c0 = 0
        for j, block in enumerate(line):
            rep = block.to_list()
            for a in range(row_sizes[i]):
                for b in range(col_sizes[j]):
                    entries[r0 + a][c0 + b] = rep[a][b]
            c0 += col_sizes[j]
        r0 += row_sizes[i]
    return DomainMatrix(entries, (sum(row_sizes), sum(col_sizes)), domain)


def left_kernel_basis(W: PolynomialMatrix, delta: int):
    """Basis of ``{v(s) : deg v <= delta, v(s) W(s) = 0}``.

    Returns a list of basis vectors, each a list of ``delta + 1`` coefficient
    rows (lists of domain elements, length r), ascending powers of s.
    """
    r, c = W.shape
    w = W.degree
    n_unknown = r * (delta + 1)
    n_eq = c * (delta + w + 1)
    dom = W.domain
    # Build T_delta^T directly: unknown x (row) times T = 0  <=>  T^T x^T = 0.
    entries = [[dom.zero] * n_unknown for _ in range(n_eq)]
    lists = [Wk.to_list() for Wk in W.coeffs]
    for i in range(delta + 1):
        for k, Wk in enumerate(lists):
            t = i + k
            for a in range(r):
                row_a = Wk[a]
                for b in range(c):
                    val = row_a[b]
                    if val:
                        entries[t * c + b][i * r + a] = val
    if n_eq == 0:
        basis_rows = [[dom.one if j == q else dom.zero for j in range(n_unknown)]
                      for q in range(n_unknown)]
    else:
        TT = DomainMatrix(entries, (n_eq, n_unknown), dom)
        basis_rows = TT.nullspace().to_list()
    return [[row[i * r:(i + 1) * r] for i in range(delta + 1)] for row in basis_rows]


def entry_polynomial(vector, index):
    """Coefficients (ascending) of entry ``index`` of a kernel vector."""
    return [coeff_row[index] for coeff_row in vector]


def poly_eval(coeffs, x, domain=None):
    """Horner evaluation of ascending coefficients at x."""
    acc = 0 if domain is None else domain.zero
    for c in reversed(coeffs):
        acc = acc * x + c
    return acc


def trim(coeffs, zero):
    coeffs = list(coeffs)
    while len(coeffs) > 1 and coeffs[-1] == zero:
        coeffs.pop()
    return coeffs


def poly_degree(coeffs, zero):
    """Degree of an ascending coefficient list (-1 for the zero polynomial)."""
    for k in range(len(coeffs) - 1, -1, -1):
        if coeffs[k] != zero:
            return k
    return -1


def to_sympy_poly_expr(coeffs, s, domain):
    """sympy expression sum_k coeffs[k] s^k."""
    return sp.Add(*[domain.to_sympy(c) * s**k for k, c in enumerate(coeffs)])


def lcm_list(items):
    return reduce(sp.lcm, items, sp.Integer(1))
