"""Exact model matching (EMMP, Varga 2017 ch. 5, Procedure EMM;
FaultDetectionTools.jl ``emmsyn``): for a reference ``Mr(s)`` (q x mf,
proper and stable) find proper stable residual filters ``Q`` with

    Q [[Gu Gd Gf], [I 0 0]] = [0 0 Mr],

one row of ``Mr`` per residual, of least order.

Method. A proper ``Q`` decoupling u and d is ``v(s) / d(s)`` with ``v`` a
polynomial kernel vector (:mod:`codegen.fdi.nullspace`, no fault
decoupled) and ``Rf = z(v) / d``. With the row ``Mr = m(s) / e(s)`` in
lowest terms (``e`` the monic least common denominator), ``z(v) e = m d``
forces ``e | d``: ``d = e t`` and ``z_j(v) = m_j t`` for every fault j.
For a degree ``k`` of ``t`` this is one homogeneous linear system in the
kernel coordinates of ``v`` (degree ``<= deg e + k``, so that ``Q`` is
proper) and the coefficients of ``t``; ``k = 0, 1, ...`` is searched in
turn and the first ``k`` with a Hurwitz ``t`` of degree ``k`` in the
solution set gives the least order ``deg e + k`` (``poles`` choose ``t``
where the set leaves it free, else ``(s + stability_degree)^k``). No
Hurwitz ``t`` up to the state dimension: ``SynthesisError`` with the
reason (``Rf`` can never equal the row, or only with the unstable zeros
of the plant as poles).

Exact over QQ at the model's parameter values (``closed_form`` False,
``method`` "model-matching"); ``Rf = Mr`` holds exactly there. The
performance measure is :func:`matching_distance`, ``||[Rf - Mr, Rw]||_inf``.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import sympy as sp
from sympy.polys.domains import QQ
from sympy.polys.matrices import DomainMatrix

from codegen.fdi.analysis import row_norm
from codegen.fdi.expressions import checked_entries
from codegen.fdi.bank import FDIBank, ResidualFilter
from codegen.fdi.nullspace import ResidualKernel
from codegen.fdi.synthesis import (DEFAULT_STABILITY_DEGREE, SynthesisError, _first_poles,
                                   _poles_per_row, require_proper)


def emm_synthesize(model, Mr, *, poles=None, stability_degree=DEFAULT_STABILITY_DEGREE, names=None,
                   max_order=None):
    """Solve the exact model-matching problem for every row of ``Mr`` (a
    q x mf matrix of proper stable rational functions of ``model.s``; the
    model's parameters may appear, taken at their values). ``poles``: as
    for :func:`~codegen.fdi.synthesis.synthesize`, for the filter poles the
    reference does not fix. Returns an :class:`FDIBank`; raises
    :class:`SynthesisError` when a row has no proper stable solution."""
    require_proper(model, "exact model matching")
    Mr = _reference(model, Mr)
    per_row = _poles_per_row(poles, Mr.shape[0])
    kernel = ResidualKernel(model, range(model.mf), (), numeric=True)
    top = model.degree_bound if max_order is None else int(max_order)
    filters = []
    for i in range(Mr.shape[0]):
        name = names[i] if names else f"r_mm{i + 1}"
        filters.append(_match_row(model, kernel, Mr[i, :], per_row[i], stability_degree, name, i, top))
    return FDIBank(tuple(filters), name=model.name)


def _reference(model, Mr):
    """The reference at the parameter values, checked: shape, proper, stable, numeric."""
    try:
        Mr = sp.Matrix(Mr if isinstance(Mr, sp.MatrixBase) else checked_entries(Mr, "Mr", SynthesisError))
    except (TypeError, ValueError, sp.SympifyError) as exc:
        raise SynthesisError(f"Mr: not a matrix ({exc})") from None
    if Mr.shape[1] != model.mf or Mr.shape[0] == 0:
        raise SynthesisError(f"Mr has shape {Mr.shape[0]}x{Mr.shape[1]}; model {model.name!r} has "
                             f"{model.mf} faults {model.fault_names}: one column per fault")
    s = model.s
    subs = model.generic_subs()
    out = Mr.applyfunc(lambda e: sp.cancel(sp.together(sp.nsimplify(sp.sympify(e, strict=True).subs(subs)))))
    for (i, j), e in np.ndenumerate(np.array(out.tolist(), dtype=object)):
        extra = e.free_symbols - {s}
        if extra:
            raise SynthesisError(f"Mr[{i},{j}] = {Mr[i, j]}: {sorted(map(str, extra))} are not "
                                 f"parameters of {model.name!r} with values")
        num, den = sp.fraction(e)
        if sp.degree(num, s) > sp.degree(den, s):
            raise SynthesisError(f"Mr[{i},{j}] = {Mr[i, j]} is not proper")
        roots = np.roots([float(c) for c in sp.Poly(den, s).all_coeffs()])
        if len(roots) and np.max(roots.real) >= 0:
            raise SynthesisError(f"Mr[{i},{j}] = {Mr[i, j]} is not stable (poles {roots.tolist()})")
    for i in range(out.shape[0]):
        if all(e == 0 for e in out[i, :]):
            raise SynthesisError(f"Mr row {i} is zero: a residual must respond to some fault")
    return out


def _match_row(model, kernel, row, poles, stability_degree, name, index, top):
    s = model.s
    parts = [sp.fraction(e) for e in row]
    e = sp.Poly(sp.lcm_list([den for _, den in parts]), s, domain=QQ).monic()
    m = [sp.Poly(num, s, domain=QQ) * e.exquo(sp.Poly(den, s, domain=QQ)) for num, den in parts]
    unstable = []
    for k in range(top + 1):
        delta = e.degree() + k
        basis = kernel.basis(delta)
        space = _solutions(kernel, basis, m, k, s)
        if not space:
            continue
        t, x = _hurwitz_member(space, k, poles, stability_degree, s, name, index)
        if t is None:
            unstable += [", ".join(f"{complex(r).real:.6g}" + (f"{complex(r).imag:+.6g}j" if abs(
                complex(r).imag) > 1e-12 else "") for r in np.roots([float(c) for c in q.all_coeffs()]))
                for q, _ in space[:1] if q.degree() > 0]
            continue
        return _filter(model, kernel, basis, x, e * t, name, index)
    why = (f"only with filter poles outside the open left half-plane (at s = {unstable[0]}: zeros "
           "of the plant's fault response the reference does not share): give the row those zeros "
           "too" if unstable else
           "Rf of no proper filter decoupling the controls and disturbances equals it (a fault "
           "the decoupling hides, or dynamics the plant cannot give)")
    raise SynthesisError(f"{model.name}: Mr row {index} = {list(row)}: no proper stable Q of order "
                         f"<= {e.degree() + top} has Rf = Mr, {why}")


def _solutions(kernel, basis, m, k, s):
    """Basis of the (t, x) with ``sum_i x_i z(b_i) = m t``, deg t <= k, t != 0,
    as (t Poly, x list)."""
    if not basis:
        return []
    z = [kernel._apply(vec, kernel.Bs, kernel.Ds) for vec in basis]  # z[i][j] ascending
    nb = len(basis)
    width = max([len(c) for zi in z for c in zi] + [q.degree() + k + 1 for q in m])
    asc = lambda P: [QQ.from_sympy(c) for c in reversed(P.all_coeffs())] if not P.is_zero else []
    rows = []  # one row per unknown (x_1..x_nb, t_0..t_k), columns: equations
    for i in range(nb):
        rows.append([c for j in range(len(m)) for c in _pad(z[i][j], width)])
    for p in range(k + 1):
        rows.append([-c for j in range(len(m)) for c in _pad([QQ.zero] * p + asc(m[j]), width)])
    eqs = [[rows[r][c] for r in range(len(rows))] for c in range(len(rows[0]))]
    null = DomainMatrix(eqs, (len(eqs), len(rows)), QQ).nullspace().to_list()
    out = []
    for vec in null:
        t = sp.Poly.from_list([QQ.to_sympy(c) for c in reversed(vec[nb:])] or [0], gens=s, domain=QQ)
        if not t.is_zero:
            out.append((t, [QQ.to_sympy(c) for c in vec[:nb]]))
    return _echelon_t(out)


def _echelon_t(space):
    """The solutions re-combined so that their t parts are independent (a
    solution with t = 0 carries no information about t and is dropped)."""
    picked = []
    for t, x in space:
        vecs = [list(q.all_coeffs()) for q, _ in picked] + [t.all_coeffs()]
        width = max(len(v) for v in vecs)
        mat = sp.Matrix([[0] * (width - len(v)) + v for v in vecs])
        if mat.rank() == len(vecs):
            picked.append((t, x))
    return picked


def _hurwitz_member(space, k, poles, stability_degree, s, name, index):
    """A (t, x) of the solution space with t Hurwitz of degree exactly k."""
    ts = [t for t, _ in space]
    wanted = []
    if poles is not None:
        factors = [s - re if size == 1 else (s - re) ** 2 + im ** 2
                   for re, im, size in _first_poles(poles, k, name, index)]
        wanted.append(sp.Poly(sp.Mul(*factors), s, domain=QQ))
    wanted.append(sp.Poly((s + sp.nsimplify(stability_degree)) ** k, s, domain=QQ))
    for target in wanted:
        weights = _in_span(ts, target)
        if weights is not None:
            return target, _combine(space, weights)
    rng = np.random.default_rng(index)
    trials = [np.eye(len(space))[i] for i in range(len(space))] + [rng.integers(-9, 10, len(space))
                                                                   for _ in range(20)]
    for w in trials:
        weights = [sp.Integer(int(c)) for c in w]
        t = sum((c * q for c, q in zip(weights, ts)), sp.Poly(0, s, domain=QQ))
        if t.degree() != k:
            continue
        roots = np.roots([float(c) for c in t.all_coeffs()]) if k else np.array([])
        if np.all(roots.real < 0):
            return t.monic(), [c / t.LC() for c in _combine(space, weights)]
    return None, None


def _in_span(ts, target):
    """Weights w with sum w_i ts_i = target, else None."""
    width = max([len(q.all_coeffs()) for q in ts] + [len(target.all_coeffs())])
    pad = lambda q: [0] * (width - len(q.all_coeffs())) + list(q.all_coeffs())
    A = sp.Matrix([pad(q) for q in ts]).T
    b = sp.Matrix(pad(target))
    try:
        sol, params = A.gauss_jordan_solve(b)
    except ValueError:
        return None
    return list(sol.subs({p: 0 for p in params}))


def _combine(space, weights):
    nb = len(space[0][1])
    return [sum((w * x[i] for w, (_, x) in zip(weights, space)), sp.Integer(0)) for i in range(nb)]


def _pad(coeffs, width):
    return list(coeffs) + [QQ.zero] * (width - len(coeffs))


def _filter(model, kernel, basis, x, d, name, index):
    """``Q = (x B) / d`` with ``d`` monic; its Rf equals the row exactly."""
    s = model.s
    xq = [QQ.from_sympy(sp.Rational(c)) for c in x]
    vec = [[sum((c * b[j][i] for c, b in zip(xq, basis)), QQ.zero) for i in range(model.p)]
           for j in range(len(basis[0]))]
    vy, vu, _ = kernel.residual_polynomials(vec)
    z = kernel._apply(vec, kernel.Bs, kernel.Ds)
    lead = d.LC()
    desc = lambda c: tuple(QQ.to_sympy(v) / lead for v in reversed(_trim(c))) or (sp.Integer(0),)
    den = tuple(c / lead for c in d.all_coeffs())
    return ResidualFilter(name=name, model=model, spec=tuple(int(any(v != 0 for v in zj)) for zj in z),
                          inputs=tuple(model.filter_inputs), numerators=tuple(desc(c) for c in vy + vu),
                          denominator=den, fault_numerators=tuple(desc(zj) for zj in z),
                          order=len(den) - 1, s=s, method="model-matching", closed_form=False)


def _trim(coeffs):
    coeffs = list(coeffs)
    while coeffs and coeffs[-1] == 0:
        coeffs.pop()
    return coeffs


def matching_distance(bank, Mr, values=None):
    """Per residual, ``||[Rf - Mr_i, Rw]||_inf`` (FaultDetectionTools.jl
    ``fdimmperf`` against a reference): 0 for an exact match without noise.
    Numeric at the parameter values (``values`` overrides, name -> number)."""
    out = []
    for i, filt in enumerate(bank):
        m = filt.model
        subs = m.generic_subs()
        if values:
            by_name = {str(k): k for k in m.parameters}
            subs.update({by_name.get(str(k), k): sp.nsimplify(v) for k, v in values.items()})
        ref = _reference(m, sp.Matrix(Mr)[i, :]) if values is None else sp.Matrix(Mr)[i, :].subs(subs)
        parts = [filt.Rf[0, j] - ref[0, j] for j in range(m.mf)] + list(filt.Rw)
        out.append(row_norm(parts, filt.s, subs))
    return out


def amm_synthesize(model, Mr, *, order=None, poles=None, stability_degree=DEFAULT_STABILITY_DEGREE,
                   names=None):
    """Approximate model matching (AMMP; FaultDetectionTools.jl ``ammsyn``):
    per row of ``Mr``, a proper stable filter decoupling u and d that
    minimises ``||[Rf - Mr_i, Rw]||_inf`` (:func:`matching_distance`).

    The denominator is fixed, ``d = e t`` (``e`` the row's denominator,
    ``t`` of degree ``order`` from ``poles``, else ``(s +
    stability_degree)^order``); the distance is then a convex function of
    the kernel coordinates ``x`` of the numerator (``Rf`` and ``Rw`` are
    linear in ``x``), minimised on a frequency grid as ``min gamma`` subject
    to ``gamma^2 >= |x Z(iw)/d - Mr(iw)|^2 + |x W(iw)/d|^2`` (SLSQP), then
    measured exactly. ``order`` None tries 0..n and keeps the lowest order
    within 1 % of the best distance. The exact solution
    (:func:`emm_synthesize`) competes where it exists. Numeric at the
    parameter values (``method`` "approximate-model-matching")."""
    require_proper(model, "approximate model matching")
    ref = _reference(model, Mr)
    per_row = _poles_per_row(poles, ref.shape[0])
    kernel = ResidualKernel(model, range(model.mf), (), numeric=True)
    orders = range(model.degree_bound + 1) if order is None else [int(order)]
    filters = []
    for i in range(ref.shape[0]):
        name = names[i] if names else f"r_mm{i + 1}"
        row = ref[i, :]
        found = []
        try:
            exact = _match_row(model, kernel, row, per_row[i], stability_degree, name, i,
                               model.degree_bound)
            found.append((matching_distance(FDIBank((exact,)), row)[0], exact.order, exact))
        except SynthesisError:
            pass
        for k in orders:
            filt = _amm_row(model, kernel, row, k, per_row[i], stability_degree, name, i)
            if filt is not None:
                found.append((matching_distance(FDIBank((filt,)), row)[0], filt.order, filt))
        if not found:
            raise SynthesisError(f"{model.name}: Mr row {i}: no proper stable filter of the orders "
                                 f"{list(orders)} decouples the controls and disturbances")
        best = min(d for d, _, _ in found)
        filters.append(min((f for f in found if f[0] <= best * 1.01 + 1e-12), key=lambda f: f[1])[2])
    return FDIBank(tuple(filters), name=model.name)


def _amm_row(model, kernel, row, k, poles, stability_degree, name, index):
    """The best filter with denominator ``e t``, ``deg t = k``; None without
    a kernel vector of the degree a proper filter allows."""
    from scipy.optimize import minimize

    s = model.s
    e = sp.Poly(sp.lcm_list([sp.fraction(x)[1] for x in row]), s, domain=QQ).monic()
    if poles is not None:
        factors = [s - re if size == 1 else (s - re) ** 2 + im ** 2
                   for re, im, size in _first_poles(poles, k, name, index)]
        t = sp.Poly(sp.Mul(*factors), s, domain=QQ)
    else:
        t = sp.Poly((s + sp.nsimplify(stability_degree)) ** k, s, domain=QQ)
    d = e * t
    basis = kernel.basis(d.degree())
    if not basis:
        return None
    subs = model.generic_subs()
    A = np.array(model.ss[0].subs(subs).evalf(), dtype=float) if model.degree_bound else np.zeros((0, 0))
    ref = [abs(z) for z in np.linalg.eigvals(A)] if A.size else []
    ref += [abs(z) for z in np.roots([float(c) for c in d.all_coeffs()])] if d.degree() else []
    ref = [r for r in ref if r > 1e-9] or [1.0]
    w = np.concatenate([[0.0], np.logspace(np.log10(min(ref)) - 2, np.log10(max(ref)) + 2, 300)])
    at = lambda coeffs: np.polyval([float(c) for c in reversed(coeffs)], 1j * w) if coeffs else 0 * w
    dw = np.polyval([float(c) for c in d.all_coeffs()], 1j * w)
    Z = np.array([[at(zj) / dw for zj in kernel._apply(vec, kernel.Bs, kernel.Ds)] for vec in basis])
    M = np.array([np.asarray(sp.lambdify(s, x, "numpy")(1j * w), dtype=complex) * np.ones(len(w))
                  for x in row])  # (mf, nw)
    if model.mw:
        Gw = sp.lambdify(s, model.Gw.subs(subs), "numpy")
        G = np.array([np.atleast_2d(np.asarray(Gw(1j * wk), dtype=complex)) for wk in w])  # (nw, p, mw)
        vy = np.array([[at([v[i] for v in vec]) / dw for i in range(model.p)] for vec in basis])
        W = np.einsum("bpw,wpk->bkw", vy, G)  # (m, mw, nw)
    else:
        W = np.zeros((len(basis), 0, len(w)))
    # stacked real least-squares form: residual(x) = x @ P - q, per frequency blocks
    P = np.concatenate([Z, W], axis=1)  # (m, mf + mw, nw)
    q = np.concatenate([M, np.zeros((W.shape[1], len(w)))], axis=0)  # (mf + mw, nw)
    Pr = np.concatenate([P.real, P.imag], axis=1)
    qr = np.concatenate([q.real, q.imag], axis=0)
    m = len(basis)
    x0 = np.linalg.lstsq(Pr.reshape(m, -1).T, qr.reshape(-1), rcond=None)[0]
    resid = lambda x: np.einsum("a,acw->cw", x, Pr) - qr
    err = lambda x: np.sum(resid(x) ** 2, axis=0)

    def jac(z):  # d/dz of gamma^2 - err_w(x), one row per frequency
        grad = -2 * np.einsum("cw,acw->wa", resid(z[:-1]), Pr)
        return np.hstack([grad, np.full((len(w), 1), 2 * z[-1])])

    g0 = float(np.sqrt(err(x0).max()))
    res = minimize(lambda z: z[-1], np.append(x0, g0 * 1.01 + 1e-12), method="SLSQP",
                   jac=lambda z: np.eye(len(z))[-1],
                   constraints=[{"type": "ineq", "fun": lambda z: z[-1] ** 2 - err(z[:-1]), "jac": jac}],
                   options={"maxiter": 300, "ftol": 1e-12})
    x = res.x[:-1] if res.success and np.sqrt(err(res.x[:-1]).max()) <= g0 else x0
    scale = np.max(np.abs(x)) or 1.0
    xq = [sp.Rational(f"{v:.12g}") for v in np.round(x / scale, 9) * scale]
    filt = _filter(model, kernel, basis, xq, d, name, index)
    return dataclasses.replace(filt, method="approximate-model-matching")
