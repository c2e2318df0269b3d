"""An independent oracle for the FDI tests: the polynomial left kernel of the
*transfer matrix* formulation, by plain sympy linear algebra over QQ.

A filter of degree delta for the row (detect S, decouple D) is a polynomial
vector [vy, vu, z] with

    [vy vu z] [[Gu Gd Gf_D Gf_S], [I 0 0 0], [0 0 0 -I]] = 0,

found from the block Toeplitz matrix of the numerator polynomials after
multiplying through by the common denominator. This shares no code with
codegen's parity-space kernel (it uses the transfer matrix computed here by
matrix inversion, not the state space), so agreement is evidence. A
descriptor model's transfer matrix is ``C (sE - A)^-1 B + D`` from the
matrices as given (sympy's own inverse); an improper transfer-matrix
model adds its polynomial part ``sum_k D_k s^k`` to the realisation's.
"""
import itertools

import sympy as sp


def numeric_state_space(model):
    subs = {sym: val for sym, val in zip(model.symbols, model.generic_values())}
    return [M.subs(subs) for M in model.ss]


def transfer_matrix(model):
    s = model.s
    subs = {sym: val for sym, val in zip(model.symbols, model.generic_values())}
    if model.descriptor is not None:
        E, A, B, C, D = (M.subs(subs) for M in model.descriptor)
        return (C * (s * E - A).inv() * B + D).applyfunc(sp.cancel)
    A, B, C, D = numeric_state_space(model)
    D = D + sum((F.subs(subs) * s**k for k, F in enumerate(model.feedthrough, start=1)),
                sp.zeros(*D.shape))
    n = A.shape[0]
    if n == 0:
        return D
    return (C * (s * sp.eye(n) - A).inv() * B + D).applyfunc(sp.cancel)


def _toeplitz_kernel(W, s, delta):
    """Basis of degree-<=delta polynomial row vectors v with v W = 0 (W polynomial)."""
    r, c = W.shape
    w = max(sp.degree(e, s) if e != 0 else 0 for e in W)
    coeff = lambda e, k: sp.Poly(e, s).coeff_monomial(s**k) if e != 0 else 0
    T = sp.zeros(r * (delta + 1), c * (delta + w + 1))
    for i in range(delta + 1):
        for k in range(w + 1):
            for a in range(r):
                for b in range(c):
                    T[i * r + a, (i + k) * c + b] = coeff(W[a, b], k)
    return [v.T for v in T.T.nullspace()], r


def min_degree(model, row, freqs=(0,), max_degree=None):
    """Least degree of a residual filter for the 0/1 row, or None (up to max_degree)."""
    G = transfer_matrix(model)
    s = model.s
    p, mu, md = model.p, model.mu, model.md
    S = [j for j, x in enumerate(row) if x]
    D = [j for j, x in enumerate(row) if not x]
    cols = [G[:, k] for k in range(mu + md)] + [G[:, mu + md + j] for j in D + S]
    top = sp.Matrix.hstack(*cols)
    k = len(S)
    W = sp.zeros(p + mu + k, top.shape[1])
    W[:p, :] = top
    for i in range(mu):
        W[p + i, i] = 1
    for i in range(k):
        W[p + mu + i, top.shape[1] - k + i] = -1
    den = sp.lcm_list([sp.fraction(sp.cancel(e))[1] for e in W])
    Wp = W.applyfunc(lambda e: sp.cancel(e * den))
    max_degree = model.degree_bound if max_degree is None else max_degree
    for delta in range(max_degree + 1):
        basis, r = _toeplitz_kernel(Wp, s, delta)
        ok = True
        for i in range(k):
            pos = p + mu + i
            zs = [[b[j * r + pos] for j in range(delta + 1)] for b in basis]
            if freqs is None:
                hit = any(any(c != 0 for c in z) for z in zs)
            else:
                hit = all(any(sp.simplify(sum(c * (sp.I * sp.nsimplify(w)) ** q
                                              for q, c in enumerate(z))) != 0 for z in zs)
                          for w in freqs)
            ok = ok and hit
        if ok:
            return delta
    return None


def achievable(model, freqs=(0,)):
    """Set of achievable rows by the oracle."""
    out = set()
    for row in itertools.product((0, 1), repeat=model.mf):
        if any(row) and min_degree(model, row, freqs) is not None:
            out.add(row)
    return out


def controllable(model):
    A, B, _, _ = numeric_state_space(model)
    n = A.shape[0]
    if n == 0:
        return True
    K = sp.Matrix.hstack(*[A**k * B for k in range(n)])
    return K.rank() == n
