"""Polynomial left nullspace of the fault detection problem for one
specification row, in parity-space form on the state space.

A residual generator is a polynomial operator ``r = vy(s) y + vu(s) u``.
With ``y = C x + D [u; d; f]`` and ``(sI - A) x = B [u; d; f]`` it is
exact for the row (detect faults S, decouple u, d and faults D) iff a
polynomial ``w(s)`` exists with

    w(s) (sI - A) = vy(s) C                (state elimination)
    w Bu + vy Du + vu = 0                  (controls decoupled)
    w Bd + vy Dd = 0,  w Bf_D + vy Df_D = 0 (disturbances, faults D)

and then the internal form is the polynomial ``z = w Bf_S + vy Df_S``
(the filter and its internal form share one realisation: Varga's
convention). Matching powers of s, ``vy = sum_j v_j s^j`` (degree delta)
fixes ``w_k = sum_{j>k} v_j C A^(j-k-1)`` and leaves the linear equations

    sum_j v_j C A^j = 0                                  (parity relation)
    sum_{j>k} v_j C A^(j-k-1) B_w + v_k D_w = 0,  k = 0..delta

in the p (delta + 1) unknowns ``v_j`` (Chow-Willsky parity space). For a
state space controllable from [u d f] this kernel equals the left kernel of
``[[Gu Gd Gf_D], [I 0 0]]``; its minimal degrees (left minimal indices) are
at most the state dimension n, so searching delta = 0..n is exhaustive, and
"some kernel vector of degree <= n has z_j(lambda) != 0" is exactly strong
detectability of f_j at lambda.

An improper model (descriptor, or improper transfer matrix) adds a
polynomial feedthrough, ``D(s) = D_0 + D_1 s + ... + D_q s^q``: the s^k
coefficient of ``w B_w + vy D_w(s)`` gains ``sum_i v_(k-i) D_w,i``, the
equations run to k = delta + q, and so that ``[vy vu] / d`` and its
internal form ``z / d`` are proper with ``deg d = delta`` the coefficients
of ``vu`` and ``z`` above s^delta must vanish (extra equations
``sum_i v_(k-i) D_x,i = 0``, k = delta+1..delta+q). A degree-delta kernel
vector is then a proper filter of order delta, so the least degree is the
least order; for a proper model (q = 0) nothing changes.
"""
from __future__ import annotations

from functools import reduce

import sympy as sp
from sympy.polys.domains import QQ
from sympy.polys.matrices import DomainMatrix

from codegen.fdi.polymatrix import matrix_at_values


def exact_left_kernel(rows, n_rows, n_cols, domain):
    """Basis (list of row lists) of ``{x : x M = 0}`` for the n_rows x n_cols
    matrix ``M`` given as a list of rows over ``domain``.

    Over a rational function field the equations are cleared of
    denominators and solved fraction-free over the polynomial ring, which
    is far faster than elimination with gcds in many parameters.
    """
    if n_rows == 0:
        return []
    if n_cols == 0:
        return [[domain.one if j == i else domain.zero for j in range(n_rows)] for i in range(n_rows)]
    eqs = [[rows[i][j] for i in range(n_rows)] for j in range(n_cols)]  # M^T
    if domain.is_Field and hasattr(domain, "get_ring") and domain != QQ:
        ring = domain.get_ring()
        cleared = []
        for eq in eqs:
            nonzero = [e for e in eq if e]
            if not nonzero:
                continue
            lcm = reduce(lambda a, b: a.lcm(b), (domain.denom(e) for e in nonzero))
            cleared.append([ring.convert(domain.numer(e) * lcm.exquo(domain.denom(e)))
                            if e else ring.zero for e in eq])
        if not cleared:
            return [[domain.one if j == i else domain.zero for j in range(n_rows)]
                    for i in range(n_rows)]
        basis = DomainMatrix(cleared, (len(cleared), n_rows), ring).nullspace().to_list()
        return [[domain.convert(e) for e in row] for row in basis]
    return DomainMatrix(eqs, (n_cols, n_rows), domain).nullspace().to_list()


class ResidualKernel:
    """Kernel of the parity equations for detecting ``detect`` while
    decoupling ``decouple`` (fault indices), u and d.

    ``numeric=True`` works over QQ at the model's (generic) parameter values.
    """

    def __init__(self, model, detect, decouple, *, numeric, values=None):
        self.model = model
        self.detect = tuple(detect)
        self.decouple = tuple(decouple)
        A, B, C, _ = model.state_space_domain
        D = model.feedthrough_domain  # (D_0, ..., D_q)
        domain = model.domain
        if numeric and domain != QQ:
            values = values if values is not None else model.generic_values()
            A, B, C = (matrix_at_values(M, values) for M in (A, B, C))
            D = tuple(matrix_at_values(M, values) for M in D)
            domain = QQ
        self.domain = domain
        self.A, self.C = A, C
        self.n = A.shape[0]
        self.p = C.shape[0]
        mu, md = model.mu, model.md
        self.mu = mu
        self.q = len(D) - 1
        f0 = mu + md
        cols = lambda idx: (_columns(B, idx), tuple(_columns(Dk, idx) for Dk in D))
        w_idx = list(range(mu, f0)) + [f0 + j for j in self.decouple]
        self.Bw, self.Dw = cols(w_idx)
        self.Bu, self.Du = cols(list(range(mu)))
        self.Bs, self.Ds = cols([f0 + j for j in self.detect])
        self._CA = [C]  # C A^k, grown on demand

    def CA(self, k):
        while len(self._CA) <= k:
            self._CA.append(self._CA[-1] * self.A)
        return self._CA[k]

    def _markov(self, j, k, Bx, Dx):
        """Coefficient block of v_j in the s^k coefficient of ``w Bx + vy Dx(s)``
        (``Dx`` the tuple of feedthrough coefficients ``D_0..D_q``)."""
        if j == k:
            return Dx[0]
        if j > k:
            return self.CA(j - k - 1) * Bx
        if k - j < len(Dx):
            return Dx[k - j]
        return None

    def basis(self, delta):
        """Basis of the degree-<=delta kernel: each vector a list of delta+1
        coefficient rows ``v_j`` (length p), ascending powers of s."""
        p, dom, q = self.p, self.domain, self.q
        blocks_per_row = []
        # (Bx, Dx, powers k): decoupled inputs at every power, then (improper
        # models only) the powers above delta of vu and z, which must vanish
        groups = [(self.Bw, self.Dw, range(delta + q + 1))]
        if q:
            high = range(delta + 1, delta + q + 1)
            groups += [(self.Bu, self.Du, high), (self.Bs, self.Ds, high)]
        for j in range(delta + 1):
            line = [self.CA(j)] if self.n else []
            for Bx, Dx, powers in groups:
                if not Bx.shape[1]:
                    continue
                for k in powers:
                    blk = self._markov(j, k, Bx, Dx)
                    line.append(blk if blk is not None else
                                DomainMatrix.zeros((p, Bx.shape[1]), dom))
            blocks_per_row.append(line)
        rows = []
        for line in blocks_per_row:
            mats = [m.to_list() for m in line]
            for a in range(p):
                rows.append([e for m in mats for e in m[a]])
        n_cols = len(rows[0]) if rows else 0
        flat = exact_left_kernel(rows, p * (delta + 1), n_cols, dom)
        return [[vec[j * p:(j + 1) * p] for j in range(delta + 1)] for vec in flat]

    def _apply(self, vector, Bx, Dx):
        """Ascending coefficient lists of ``w Bx + vy Dx(s)`` (one per column;
        degree delta + q, the top q zero for a kernel vector)."""
        delta = len(vector) - 1
        m = Bx.shape[1]
        dom = self.domain
        out = [[dom.zero] * (delta + self.q + 1) for _ in range(m)]
        for j, vj in enumerate(vector):
            if not any(vj):
                continue
            row = DomainMatrix([list(vj)], (1, self.p), dom)
            for k in range(j + len(Dx)):
                blk = self._markov(j, k, Bx, Dx)
                vals = (row * blk).to_list()[0]
                for c in range(m):
                    out[c][k] += vals[c]
        return out

    def residual_polynomials(self, vector):
        """(vy, vu, z): ascending coefficient lists of the filter's y entries,
        u entries (``vu = -(w Bu + vy Du)``) and the detected faults' internal form."""
        vy = [[row[i] for row in vector] for i in range(self.p)]
        vu = [[-c for c in col] for col in self._apply(vector, self.Bu, self.Du)]
        z = self._apply(vector, self.Bs, self.Ds)
        return vy, vu, z

    def z_polynomial(self, vector, fault_index):
        """Ascending coefficients of the internal form's numerator for one detected fault."""
        col = [self.detect.index(fault_index)]
        return self._apply(vector, _columns(self.Bs, col),
                           tuple(_columns(Dk, col) for Dk in self.Ds))[0]


def _columns(M, idx):
    """Columns ``idx`` of a DomainMatrix (which may have no rows)."""
    if M.shape[0] == 0:
        return DomainMatrix.zeros((0, len(idx)), M.domain)
    return M.extract(list(range(M.shape[0])), list(idx))


def responds(coeffs, freqs, domain):
    """Whether a polynomial (ascending coefficients) is nonzero (freqs None) or
    nonzero at every s = i w, w in freqs (real and imaginary parts exactly)."""
    if freqs is None:
        return any(c != domain.zero for c in coeffs)
    return all(value_at_frequency_nonzero(coeffs, w, domain) for w in freqs)


def value_at_frequency_nonzero(coeffs, w, domain):
    """p(i w) != 0 for a polynomial with ascending coefficients in ``domain``."""
    w = w if isinstance(w, sp.Rational) else sp.Rational(repr(float(w)))
    if w == 0:
        return coeffs[0] != domain.zero
    re, im = domain.zero, domain.zero
    wk = domain.one
    wq = domain.convert(w)
    for k, c in enumerate(coeffs):
        term = c * wk
        if k % 4 == 0:
            re += term
        elif k % 4 == 1:
            im += term
        elif k % 4 == 2:
            re -= term
        else:
            im -= term
        wk = wk * wq
    return re != domain.zero or im != domain.zero


def detectable(kernel, fault_index, freqs, degree):
    """Some kernel vector of degree <= ``degree`` responds to the fault (at each
    frequency of ``freqs`` separately: a generic combination then responds at all)."""
    basis = kernel.basis(degree)
    dom = kernel.domain
    zs = [kernel.z_polynomial(v, fault_index) for v in basis]
    groups = [None] if freqs is None else [[w] for w in freqs]
    return all(any(responds(z, g, dom) for z in zs) for g in groups)


def _integer_vector(values):
    """The rational vector scaled to coprime integers (its span is all that matters)."""
    from math import gcd, lcm

    den = lcm(*(int(v.denominator) for v in values)) if values else 1
    ints = [int(v.numerator) * (den // int(v.denominator)) for v in values]
    g = gcd(*ints)
    return [x // g for x in ints] if g > 1 else ints


def fault_subspaces(model, freqs):
    """Every fault's internal form over the kernel decoupling u and d only.

    With ``b_1..b_m`` a basis of that kernel's degree-<=n vectors (n the
    state dimension) a kernel vector is ``x B`` (x in QQ^m), and fault j
    reaches it through ``z_j = x Z_j``, ``Z_j`` the m x (n+1) matrix of the
    coefficients of ``z_j(b_i)``. Decoupling faults D restricts x to the
    annihilator of the columns of ``Z_D`` -- exactly the parity equations a
    :class:`ResidualKernel` for D solves -- so fault j is detectable with D
    decoupled iff some *probe* of j lies outside the span of the columns of
    ``Z_D``. Probes: the columns of ``Z_j`` (``freqs`` None: any nonzero
    response), else per frequency w the pair ``Re, Im z_j(i w)`` as vectors
    in QQ^m (one pair must leave the span for every w).

    Returns ``(blocks, probes)``: per fault the integer columns of ``Z_j``
    and the list of probe groups (each group: vectors of which one must
    leave the span).
    """
    kernel = ResidualKernel(model, range(model.mf), (), numeric=True)
    degree = model.degree_bound
    basis = kernel.basis(degree)
    z = [kernel._apply(v, kernel.Bs, kernel.Ds) for v in basis]  # z[i][j][k]
    blocks, probes = [], []
    for j in range(model.mf):
        cols = [[z[i][j][k] for i in range(len(basis))] for k in range(degree + 1)]
        blocks.append([_integer_vector(c) for c in cols])
        if freqs is None:
            probes.append([blocks[-1]])
            continue
        groups = []
        for w in freqs:
            w = w if isinstance(w, sp.Rational) else sp.Rational(repr(float(w)))
            re, im = [QQ.zero] * len(basis), [QQ.zero] * len(basis)
            wk = QQ.one
            for k, col in enumerate(cols):
                sign, part = ((1, re), (1, im), (-1, re), (-1, im))[k % 4]
                for i, c in enumerate(col):
                    part[i] += sign * wk * c
                wk *= QQ.convert(w)
            groups.append([_integer_vector(re), _integer_vector(im)])
        probes.append(groups)
    return blocks, probes
