"""The realisation algebra of a synthesis model, exact over QQ(parameters)(s):

* :func:`ss_polynomial_form` - ``det(sI - A)`` and ``N(s) = C adj(sI - A) B + D det(sI - A)``
  (Faddeev-LeVerrier), so ``G(s) = N(s) / det(sI - A)``;
* :func:`descriptor_transfer` - ``C (sE - A)^-1 B + D`` of a descriptor system;
* :func:`realisation` / :func:`controllable_realisation` - a state space of a
  transfer matrix: its proper part in controller form, and its polynomial part.

The model (:mod:`codegen.fdi.model`) holds one representation and reaches the
others through these functions, as python-control keeps one per module.
"""
from __future__ import annotations

import sympy as sp
from sympy.polys.matrices import DomainMatrix

from codegen.fdi.errors import ModelError
from codegen.fdi.polymatrix import PolynomialMatrix


def ss_polynomial_form(A, B, C, D, domain):
    """Faddeev-LeVerrier: det(sI - A) and N(s) = C adj(sI - A) B + D det(sI - A)."""
    n = A.shape[0]
    p, m = D.shape
    conv = lambda M: domain_matrix(M, domain)
    Dm = conv(D)
    if n == 0:
        return [domain.one], PolynomialMatrix((Dm,), domain)
    Am, Bm, Cm = conv(A), conv(B), conv(C)
    eye = DomainMatrix.eye(n, domain)
    # char poly s^n + c[n-1] s^(n-1) + ... + c[0]; adj(sI - A) = sum_k M_k s^(n-k)
    c = [domain.zero] * n + [domain.one]
    M = eye
    Ms = [M]
    for k in range(1, n + 1):
        AM = Am * M
        c[n - k] = -_trace(AM, domain) / domain.convert(k)
        if k < n:
            M = AM + eye * c[n - k]
            Ms.append(M)
    # adj(sI - A) = sum_{j=0}^{n-1} s^j Ms[n-1-j]
    coeffs = []
    for j in range(n + 1):
        term = Dm * c[j]
        if j < n:
            term = term + Cm * Ms[n - 1 - j] * Bm
        coeffs.append(term)
    return c, PolynomialMatrix(tuple(coeffs), domain)


def rational_matrix(den, N, dom, s):
    """``N(s) / den(s)`` (ascending coefficients over ``dom``) as a sympy Matrix, entries cancelled."""
    den_expr = sp.Add(*[dom.to_sympy(c) * s**k for k, c in enumerate(den)])
    p, m = N.shape
    lists = [c.to_list() for c in N.coeffs]
    return sp.Matrix(p, m, lambda i, j: sp.cancel(
        sp.Add(*[dom.to_sympy(L[i][j]) * s**k for k, L in enumerate(lists)]) / den_expr))


def _trace(M, domain):
    rows = M.to_list()
    return sum((rows[i][i] for i in range(len(rows))), domain.zero)


def domain_matrix(M, domain):
    if 0 in M.shape:
        return DomainMatrix.zeros(M.shape, domain)
    return DomainMatrix([[domain.from_sympy(e) for e in row] for row in M.tolist()], M.shape, domain)


def realisation(G, s):
    """``((A, B, C, D), (D_1, ..., D_q))``: a controllable realisation of the
    proper part of ``G`` and its polynomial part ``sum_k D_k s^k`` (k >= 1;
    empty for a proper ``G``). Each improper entry is split by polynomial
    division, ``n/d = quo + rem/d``; the constant term of ``quo`` stays in D."""
    p, m = G.shape
    quotients = {}
    for i, j in ((i, j) for i in range(p) for j in range(m)):
        num, den = sp.fraction(sp.cancel(sp.together(G[i, j])))
        if sp.degree(num, s) > sp.degree(den, s):
            quo, _ = sp.div(num, den, s)
            quotients[(i, j)] = sp.Poly(quo, s)
    if not quotients:
        return controllable_realisation(G, s), ()
    q = max(P.degree() for P in quotients.values())
    feed = [sp.zeros(p, m) for _ in range(q)]
    proper = sp.Matrix(G)
    for (i, j), P in quotients.items():
        high = sp.Integer(0)
        for (k,), c in P.terms():
            if k:
                feed[k - 1][i, j] = sp.cancel(c)
                high += c * s**k
        proper[i, j] = sp.cancel(sp.together(G[i, j] - high))
    return controllable_realisation(proper, s), tuple(feed)


def descriptor_transfer(E, A, B, C, D, s, values=None, states=()):
    """``C (sE - A)^-1 B + D`` exactly, over QQ(parameters, s).

    Raises :class:`ModelError` when the pencil ``A - sE`` is not regular,
    ``det(sE - A)`` identically zero in ``s`` (symbolically, or at the
    parameter ``values`` {Symbol: number}): the equations then do not
    determine the states from the inputs."""
    symbols = sorted((E.free_symbols | A.free_symbols | B.free_symbols | C.free_symbols
                      | D.free_symbols) - {s}, key=str)
    domain = sp.QQ.frac_field(*symbols, s)
    pencil = domain_matrix(s * E - A, domain)
    det = domain.to_sympy(pencil.det())
    what = f"states {list(states)}" if states else "the states"
    if det == 0:
        raise ModelError(f"the descriptor pencil A - sE is not regular: det(sE - A) = 0 for every s, "
                         f"so the equations do not determine {what} from the inputs "
                         "(an algebraic equation repeats or contradicts the others)")
    num = sp.fraction(sp.cancel(det))[0]
    if values and sp.expand(num.subs(values)) == 0:
        raise ModelError(f"the descriptor pencil A - sE is not regular at the parameter values "
                         f"{ {str(k): v for k, v in values.items()} }: det(sE - A) = {sp.factor(det)} "
                         f"vanishes for every s there, so the equations do not determine {what}")
    X = pencil.lu_solve(domain_matrix(B, domain))
    G = domain_matrix(C, domain) * X + domain_matrix(D, domain)
    rows = G.to_list()
    return sp.Matrix(len(rows), B.shape[1], lambda i, j: sp.cancel(domain.to_sympy(rows[i][j])))


def controllable_realisation(G, s):
    """(A, B, C, D) of a proper transfer matrix, one controller-form block per
    column: column j = n_j(s)/d_j(s) with d_j monic, the least common
    denominator of the column, gives ``A_j`` companion, ``B_j = e_last``,
    ``C_j`` the coefficients of ``n_j - D_j d_j``. Controllable by construction."""
    p, m = G.shape
    blocks_A, cols_B, blocks_C = [], [], []
    D = sp.zeros(p, m)
    for j in range(m):
        parts = [sp.fraction(sp.cancel(sp.together(G[i, j]))) for i in range(p)]
        den = sp.lcm_list([d for _, d in parts]) if parts else sp.Integer(1)
        dpoly = sp.Poly(den, s)
        lead = dpoly.LC()
        dpoly = sp.Poly(sp.cancel(dpoly.as_expr() / lead), s)
        order = dpoly.degree()
        a = [sp.cancel(c) for c in reversed(dpoly.all_coeffs())]  # ascending, a[order] = 1
        Cj = sp.zeros(p, order)
        for i, (num, d) in enumerate(parts):
            npoly = sp.Poly(sp.cancel(num * dpoly.as_expr() / d), s)
            if npoly.degree() > order:
                raise ModelError(f"G[{i},{j}] is not proper in {s}")
            coeffs = [sp.cancel(c) for c in reversed(npoly.all_coeffs())]
            coeffs += [sp.Integer(0)] * (order + 1 - len(coeffs))
            D[i, j] = coeffs[order]
            for k in range(order):
                Cj[i, k] = sp.cancel(coeffs[k] - D[i, j] * a[k])
        Aj = sp.zeros(order, order)
        for k in range(order - 1):
            Aj[k, k + 1] = 1
        for k in range(order):
            Aj[order - 1, k] = -a[k]
        blocks_A.append(Aj)
        cols_B.append(order)
        blocks_C.append(Cj)
    n = sum(cols_B)
    A = sp.diag(*blocks_A) if n else sp.zeros(0, 0)
    B = sp.zeros(n, m)
    row = 0
    for j, order in enumerate(cols_B):
        if order:
            B[row + order - 1, j] = 1
        row += order
    C = sp.Matrix.hstack(*blocks_C) if n else sp.zeros(p, 0)
    return A, B, C, D
