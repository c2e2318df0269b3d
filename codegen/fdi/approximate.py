"""Approximate fault detection and isolation (AFDP/AFDIP, Varga 2017 ch. 5,
Procedures AFD and AFDI): one residual per spec row that decouples u, d and
the row's 0-faults exactly and, among all such filters, maximises the
fault-to-noise gap

    gap = beta / gamma,   beta = min_j ||Rf_j||_-,   gamma = ||Rw||_inf

(the definitions of :func:`codegen.fdi.analysis.performance`: with
``freqs`` the fault side is ``min_j min_w |Rf_j(iw)|`` over those
frequencies, without it ``min_j ||Rf_j||_inf``).

Method. At a degree delta the decoupling filters are ``Q = x N(s) / d(s)``
with ``N`` the parity-space kernel basis (:mod:`codegen.fdi.nullspace`),
``x`` a constant row and ``d`` a stable denominator; fault ``j`` reaches
the residual through the polynomial ``z_j(x) / d`` and noise ``k`` through
``W_k(x) / d``, ``W_k = vy Gw_k``. For every stable ``d``, pointwise
``|Rf_j(iw)| / ||Rw||_inf <= |z_j(iw)| / |W(iw)|`` (``|W|^2 = sum_k
|W_k|^2``), so

    g(x) = min_j sup_w |z_j(x, iw)| / |W(x, iw)|

bounds the gap of every filter built on ``x``, and the *whitening*
denominator ``d = phi``, the Hurwitz spectral factor with ``phi(s) phi(-s) =
sum_k W_k(s) W_k(-s)`` (Varga's quasi-co-outer factor of ``Rw``), attains it:
then ``|Rw(iw)| = 1`` at every frequency. ``x`` is chosen to maximise
``g`` (for a single fault and frequency the maximum of a generalised
Rayleigh quotient, else a multi-start search), the filter is realised with
``phi``, and its gap is measured exactly (critical points, no grid) against
the exact-synthesis filter of the row, of which it keeps the better.
Non-standard cases get the nearest stable completion, and every design
keeps its poles within a speed limit ``fastest_pole`` (default ten times
the fastest dynamics of the model, rad/s): noise that does not reach some
frequency lets ``g`` grow there without bound (a resonance where the noise
vanishes, or a gain rising beyond the model's bandwidth), so whitening
roots get a damping ratio of at least ``MIN_DAMPING`` (a root on the axis
moves there; one at the origin to ``-stability_degree``), roots faster
than the limit are moved onto it, and poles the whitening factor does not
supply (noise of lower degree than the filter) are placed at
``-fastest_pole``. The measured gap says what this costs, and the search
keeps the filter whose *measured* gap is largest.

The coefficients are numbers at the model's parameter values (configured,
seeded generic where unset): ``ResidualFilter.closed_form`` is False, the
decoupling is exact over QQ at those values. When the noise can be
decoupled exactly as well (gap infinite) the filter is the exact synthesis
with the noise as disturbances, closed form in the parameters.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import sympy as sp
from scipy.linalg import eigh
from scipy.optimize import minimize
from sympy.polys.domains import QQ

from codegen.fdi.analysis import performance
from codegen.fdi.bank import FDIBank, ResidualFilter
from codegen.fdi.nullspace import ResidualKernel, responds
from codegen.fdi.synthesis import (DEFAULT_STABILITY_DEGREE, SynthesisError, _default_name,
                                   require_proper,
                                   _normalise_spec, least_degree, synthesize)

GRID_POINTS = 400  # frequency grid of the search (the chosen filter's gap is measured exactly)
RANDOM_STARTS = 8  # seeded random starting points of the multi-start search
IMPROVEMENT = 1e-6  # relative gap gain below which the lower-order / exact candidate is kept
MIN_DAMPING = 0.1  # least damping ratio of a whitening pole (an axis zero of the noise is moved there)


def afd_synthesize(model, spec, *, freqs=None, gap_target=None, max_order=None, fastest_pole=None,
                   stability_degree=DEFAULT_STABILITY_DEGREE, names=None, seed=0):
    """Solve the approximate FDI problem for every row of ``spec``; an :class:`FDIBank`.

    ``freqs``: None (weak detection, fault side ``||Rf_j||_inf`` over the
    whole axis) or frequencies in rad/s (strong detection there, fault side
    ``min_w |Rf_j(iw)|``), as :func:`~codegen.fdi.analysis.performance`
    measures. ``gap_target``: the least order (from the row's least order
    up to ``max_order``, default the state dimension) whose best gap
    reaches it; SynthesisError when none does. Without a target the order
    is the row's least order (``max_order`` raises it: the best gap over
    the orders searched, lower order kept unless strictly better).
    ``fastest_pole`` (rad/s, > 0): the speed limit of the filter's poles
    and where the poles the whitening factor does not supply go (default
    ten times the fastest dynamics). ``stability_degree`` (rad/s): where a
    whitening root at the origin is moved.
    """
    rows = _normalise_spec(model, spec)
    require_proper(model, "the approximate synthesis")
    freqs = _check_freqs(freqs)
    if gap_target is not None and not (np.isfinite(float(gap_target)) and float(gap_target) > 0):
        raise SynthesisError(f"gap_target {gap_target!r}: expected a positive finite number")
    if fastest_pole is not None and not (np.isfinite(float(fastest_pole)) and float(fastest_pole) > 0):
        raise SynthesisError(f"fastest_pole {fastest_pole!r}: expected a positive number (rad/s)")
    if max_order is not None and (int(max_order) != max_order or max_order < 0):
        raise SynthesisError(f"max_order {max_order!r}: expected a non-negative integer")
    filters = []
    for i, row in enumerate(rows):
        row = tuple(int(x) for x in row)
        name = names[i] if names else _default_name(model, row)
        design = _RowDesign(model, row, name, freqs, stability_degree, fastest_pole, seed)
        filters.append(design.solve(gap_target, max_order))
    return FDIBank(tuple(filters), name=model.name)


def _check_freqs(freqs):
    if freqs is None:
        return None
    out = tuple(freqs)
    if not out or any(not np.isfinite(float(w)) or float(w) < 0 for w in out):
        raise SynthesisError(f"freqs {list(out)!r}: expected finite non-negative frequencies (rad/s)")
    return out


def _poly(coeffs, s):
    """Poly over QQ from ascending domain coefficients."""
    return sp.Poly.from_list(list(reversed(coeffs)) or [0], gens=s, domain=QQ)


def _gap(filt, freqs):
    return performance(FDIBank((filt,)), freqs)[0].gap


class _RowDesign:
    """One spec row: the exact reference, the noise-decoupled alternative,
    and the gap-maximising filter per degree."""

    def __init__(self, model, row, name, freqs, stability_degree, fastest_pole, seed):
        self.model, self.row, self.name, self.freqs = model, row, name, freqs
        self.stability_degree = stability_degree
        self.rng = np.random.default_rng(seed)
        self.s = model.s
        self.detect = [j for j, x in enumerate(row) if x]
        decouple = [j for j, x in enumerate(row) if not x]
        self.kernel = ResidualKernel(model, self.detect, decouple, numeric=True)
        self.degree = least_degree(model, self.kernel, row, freqs)
        subs = model.generic_subs()
        self._noise_transfer(subs)
        A = np.array(model.ss[0].subs(subs).evalf(), dtype=float) if model.degree_bound else np.zeros((0, 0))
        ref = [abs(z) for z in np.linalg.eigvals(A)] if A.size else []
        ref += [abs(z) for z in np.roots([float(c) for c in self.dw.all_coeffs()])] if self.dw.degree() > 0 else []
        ref += [float(w) for w in freqs or ()]
        ref = [r for r in ref if r > 1e-9] or [1.0]
        self.fastest_pole = float(fastest_pole) if fastest_pole is not None else 10 * max(ref)
        self.grid = np.concatenate([[0.0], np.logspace(np.log10(min(ref)) - 2,
                                                       np.log10(self.fastest_pole), GRID_POINTS)])

    def _noise_transfer(self, subs):
        """``Gw = Ghat / dw`` at the parameter values: ``dw`` the monic lcm of the
        denominators, ``Ghat`` polynomial (p x mw of Poly over QQ)."""
        s, m = self.s, self.model
        entries = [[sp.fraction(sp.cancel(sp.together(sp.nsimplify(m.Gw[i, k].subs(subs)))))
                    for k in range(m.mw)] for i in range(m.p)]
        dw = sp.Poly(1, s, domain=QQ)
        for row in entries:
            for _, den in row:
                dw = dw.lcm(sp.Poly(den, s, domain=QQ))
        self.dw = dw.monic()
        self.Ghat = [[sp.Poly(num, s, domain=QQ) * self.dw.exquo(sp.Poly(den, s, domain=QQ))
                      for num, den in row] for row in entries]

    # ------------------------------------------------------------ the solution
    def solve(self, gap_target, max_order):
        model, row = self.model, self.row
        if not model.mw:
            return self._exact()  # nothing to attenuate: the gap is infinite
        self._check_separable()
        top = max_order if max_order is not None else (model.degree_bound if gap_target else self.degree)
        free = self._noise_free_degree()
        best = self._exact()
        best_gap = _gap(best, self.freqs)
        for delta in range(self.degree, max(top, self.degree) + 1):
            if free is not None and delta >= free:
                return self._noise_decoupled()
            for cand in self._candidates(delta):
                gap = _gap(cand, self.freqs)
                if gap > best_gap * (1 + IMPROVEMENT):
                    best, best_gap = cand, gap
            if gap_target is not None and best_gap >= gap_target:
                return best
        if gap_target is not None:
            raise SynthesisError(
                f"{model.name}: spec row {list(row)} over {model.fault_names}: the best fault-to-noise "
                f"gap up to order {max(top, self.degree)} is {best_gap:.6g} (order {best.order}), "
                f"below the target {gap_target:g}" + ("" if max_order is None else
                                                      "; raise max_order or lower the target"))
        return best

    def _exact(self):
        """The exact synthesis of the row (the reference the search must beat)."""
        bank = synthesize(self.model, [self.row], freqs=self.freqs, names=[self.name])
        return dataclasses.replace(bank[0], method="approximate")

    def _noise_free_degree(self):
        """Least degree at which the row is achievable with the noise decoupled too, else None."""
        free = self.model.noise_as_disturbances()
        decouple = [j for j, x in enumerate(self.row) if not x]
        try:
            return least_degree(free, ResidualKernel(free, self.detect, decouple, numeric=True),
                                self.row, self.freqs)
        except SynthesisError:
            return None

    def _noise_decoupled(self):
        """Exact synthesis with the noise as disturbances: gap infinite, closed form."""
        free = self.model.noise_as_disturbances()
        bank = synthesize(free, [self.row], freqs=self.freqs, names=[self.name])
        return dataclasses.replace(bank[0], model=self.model, method="approximate")

    def _check_separable(self):
        """A detected fault whose response equals a combination of the noise
        responses for *every* decoupling filter has no gap to attain."""
        data = self._polynomials(self.model.degree_bound)
        if not data["basis"]:
            return
        stack = lambda polys: [c for p in polys for c in _padded(p, data["width"])]
        noise = [stack(data["M"][k]) for k in range(self.model.mw)]
        noise = [v for v in noise if any(v)]
        for jj, j in enumerate(self.detect):
            fault = stack([z * self.dw for z in data["z"][jj]])
            rank = lambda vs: sp.Matrix(vs).rank() if vs else 0
            if noise and rank(noise + [fault]) == rank(noise):
                coeff = sp.Matrix(noise).T.solve_least_squares(sp.Matrix(fault)) if len(noise) else None
                which = ", ".join(self.model.noise_names)
                raise SynthesisError(
                    f"{self.model.name}: spec row {list(self.row)}: fault {self.model.fault_names[j]} "
                    f"reaches every decoupling residual exactly as a combination of the noise "
                    f"inputs ({which}; weights {[float(c) for c in coeff]}): no filter separates "
                    "them, so there is no fault-to-noise gap to maximise; model that noise as a "
                    "disturbance or drop it")

    # ------------------------------------------------------------- the search
    def _polynomials(self, delta):
        """Per basis vector of degree ``delta``: vy, vu, z (detected faults) and
        the noise numerators ``M_k = vy Ghat_k`` (Poly over QQ)."""
        s, p, mw = self.s, self.model.p, self.model.mw
        basis = self.kernel.basis(delta)
        out = {"basis": basis, "vy": [], "vu": [], "z": [[] for _ in self.detect],
               "M": [[] for _ in range(mw)]}
        for vec in basis:
            vy, vu, z = self.kernel.residual_polynomials(vec)
            vy = [_poly(c, s) for c in vy]
            out["vy"].append(vy)
            out["vu"].append([_poly(c, s) for c in vu])
            for jj, c in enumerate(z):
                out["z"][jj].append(_poly(c, s))
            for k in range(mw):
                out["M"][k].append(sum((vy[i] * self.Ghat[i][k] for i in range(p)),
                                       sp.Poly(0, s, domain=QQ)))
        polys = [q for group in (out["z"], out["M"]) for g in group for q in g]
        out["width"] = max([q.degree() for q in polys] + [0]) + self.dw.degree() + 1
        return out

    def _candidates(self, delta):
        """Filters from the best few combinations of the degree-``delta`` basis."""
        data = self._polynomials(delta)
        m = len(data["basis"])
        fault_w = self.grid if self.freqs is None else np.array([float(w) for w in self.freqs])
        at = lambda P, w: np.polyval([float(c) for c in P.all_coeffs()], 1j * w)
        dwf = at(self.dw, fault_w)
        Z = np.array([[at(P, fault_w) * dwf for P in group] for group in data["z"]])  # (nf, m, nw)
        Mg = np.array([[at(P, self.grid) for P in group] for group in data["M"]])      # (mw, m, ng)
        Mf = np.array([[at(P, fault_w) for P in group] for group in data["M"]])
        gram = np.einsum("kag,kbg->ab", Mg, Mg.conj()).real
        scale = np.trace(gram) / max(m, 1) or 1.0
        L = np.linalg.cholesky(gram / scale + 1e-10 * np.eye(m))
        Linv = np.linalg.inv(L).T  # x = Linv @ y

        def bound(x):
            zf = np.abs(np.einsum("a,jaw->jw", x, Z))
            wn = np.sqrt(np.sum(np.abs(np.einsum("a,kaw->kw", x, Mf)) ** 2, axis=0))
            wn = np.maximum(wn, 1e-13 * (wn.max() if wn.size and wn.max() > 0 else 1.0))
            q = zf / wn
            return float(np.min(q.max(axis=1) if self.freqs is None else q.min(axis=1)))

        objective = lambda y: -np.log(bound(Linv @ y) + 1e-300)
        starts = [np.eye(m)[i] for i in range(m)] + [self.rng.standard_normal(m)
                                                       for _ in range(RANDOM_STARTS)]
        starts += [np.linalg.solve(Linv, x) for x in self._eigen_directions(Z, Mf)]
        found = []
        for y0 in starts:
            res = minimize(objective, y0 / (np.linalg.norm(y0) or 1.0), method="Nelder-Mead",
                           options={"xatol": 1e-9, "fatol": 1e-12, "maxiter": 400 * max(m, 2)})
            found.append((res.fun, Linv @ res.x))
        found.sort(key=lambda t: t[0])
        out, seen = [], []
        for _, x in found:
            x = x / np.max(np.abs(x))
            if any(min(np.linalg.norm(x - y), np.linalg.norm(x + y)) < 1e-6 for y in seen):
                continue
            seen.append(x)
            filt = self._realise(data, x)
            if filt is not None:
                out.append(filt)
            if len(out) == 3:
                break
        return out

    def _eigen_directions(self, Z, Mf):
        """Per detected fault, the generalised eigenvector maximising
        ``|x z_j(iw)|^2 / |x W(iw)|^2`` at its best frequency (the exact
        optimum of a single-fault, single-frequency problem)."""
        out = []
        m = Z.shape[1]
        for Zj in Z:
            best = (-np.inf, None)
            for w in range(Zj.shape[1]):
                a = Zj[:, w]
                A = np.outer(a, a.conj()).real
                B = sum(np.outer(Mk[:, w], Mk[:, w].conj()).real for Mk in Mf)
                B = B + 1e-10 * (np.trace(B) / m or 1.0) * np.eye(m)
                vals, vecs = eigh(A, B)
                if vals[-1] > best[0]:
                    best = (vals[-1], vecs[:, -1])
            if best[1] is not None:
                out.append(best[1])
        return out

    # ---------------------------------------------------------- realisation
    def _realise(self, data, x):
        """The filter ``x N dw' / (phi (s + a)^e)`` with exact rational ``x``;
        None when it misses a detected fault at ``freqs``."""
        s, model = self.s, self.model
        xq = [sp.Rational(f"{v:.12g}") for v in x]
        comb = lambda polys: sum((sp.Poly(c, s, domain=QQ) * q for c, q in zip(xq, polys) if c),
                                 sp.Poly(0, s, domain=QQ))
        vy = [comb([b[i] for b in data["vy"]]) for i in range(model.p)]
        vu = [comb([b[i] for b in data["vu"]]) for i in range(model.mu)]
        z = [comb(group) for group in data["z"]]
        M = [comb(group) for group in data["M"]]
        if not all(responds(_ascending(zj), self.freqs, QQ) for zj in z):
            return None
        g = self.dw
        for Mk in M:
            g = g.gcd(Mk)
        dw1 = self.dw.exquo(g)
        M = [Mk.exquo(g) if not Mk.is_zero else Mk for Mk in M]
        phi = self._spectral_factor(M)
        nums = [e * dw1 for e in vy + vu]
        fnums = [zj * dw1 for zj in z]
        top = max(q.degree() for q in nums + fnums)
        den = phi
        if top > phi.degree():
            den = den * sp.Poly((s + sp.Rational(f"{self.fastest_pole:.12g}")) ** (top - phi.degree()), s,
                                domain=QQ)
        den = den.monic()
        scale = sp.Integer(1)
        for zj in fnums:
            if zj.eval(0) != 0:
                scale = den.eval(0) / zj.eval(0)
                break
        desc = lambda P: tuple(sp.Rational(c) * scale for c in P.all_coeffs()) if not P.is_zero \
            else (sp.Integer(0),)
        fault_numerators = [(sp.Integer(0),)] * model.mf
        for j, zj in zip(self.detect, fnums):
            fault_numerators[j] = desc(zj)
        return ResidualFilter(name=self.name, model=model, spec=self.row,
                              inputs=tuple(model.filter_inputs),
                              numerators=tuple(desc(e) for e in nums),
                              denominator=tuple(sp.Rational(c) for c in den.all_coeffs()),
                              fault_numerators=tuple(fault_numerators), order=den.degree(), s=s,
                              method="approximate", closed_form=False)

    def _spectral_factor(self, M):
        """Hurwitz ``phi`` (Poly over QQ, 12 significant digits) with
        ``phi(s) phi(-s) = sum_k M_k(s) M_k(-s)``; roots on the imaginary axis
        moved into the left half-plane (the non-standard case)."""
        s = self.s
        P = sum((Mk * Mk.compose(sp.Poly(-s, s, domain=QQ)) for Mk in M), sp.Poly(0, s, domain=QQ))
        coeffs = np.array([float(c) for c in P.all_coeffs()])
        deg = (len(coeffs) - 1) // 2
        if deg == 0:
            return sp.Poly(1, s, domain=QQ)
        roots = sorted(np.roots(coeffs), key=lambda r: r.real)[:deg]
        moved = []
        for r in roots:
            size = abs(r)
            if size < 1e-9:
                r = complex(-self.stability_degree, 0)
            elif -r.real < MIN_DAMPING * size:
                r = size * complex(-MIN_DAMPING, np.copysign(np.sqrt(1 - MIN_DAMPING ** 2), r.imag))
            if abs(r) > self.fastest_pole:
                r = r * self.fastest_pole / abs(r)
            moved.append(r)
        phi = np.real(np.poly(moved))
        return sp.Poly([sp.Rational(f"{c:.12g}") for c in phi], s, domain=QQ)


def _ascending(P):
    """Ascending QQ coefficients of a Poly."""
    return [QQ.from_sympy(c) for c in reversed(P.all_coeffs())]


def _padded(P, width):
    """Ascending coefficients of ``P`` padded with zeros to ``width``."""
    c = list(reversed(P.all_coeffs())) if not P.is_zero else []
    return c + [0] * (width - len(c))
