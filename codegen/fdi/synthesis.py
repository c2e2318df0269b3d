"""Nullspace synthesis for the exact fault detection and isolation problem
(EFDIP, Varga 2017), one filter per specification row, in three steps:

1. *Nullspace basis*: the polynomial left kernel of
   ``[[Gu Gd Gf_D], [I 0 0]]`` (faults with 0 in the row decoupled like
   disturbances), carried with the fault part ``z = vy Gf_S`` so the
   internal form stays polynomial (:mod:`codegen.fdi.nullspace`).
2. *Least order*: the kernel vectors of degree 0, 1, 2, ... are searched in
   turn; the first degree holding a vector that responds to every fault of
   the row (strongly at ``freqs`` if given) is the least McMillan degree.
   The search runs exactly over QQ at the parameter values, then the
   vector is computed once over QQ(parameters), so every coefficient is a
   closed-form function of the physical parameters.
3. *Stable coprime factor*: ``Q = [vy vu] / d`` with a monic Hurwitz ``d``
   of the same degree: ``poles`` if given; else an entry of the vector that
   is itself Hurwitz of full degree (the plant's or preprocessing's own
   poles, as in the paper's Eqs. 11, 14, 17); else ``(s + stability_degree)^n``.
   Without ``poles``, a factor under which a detected fault's step response
   swings the wrong way by more than :data:`INVERSE_RESPONSE` of its final
   value (a right-half-plane zero of ``Rf``: an unstable plant pole that a
   sensor fault's residual must cancel) is replaced by ``(s + p)^n`` with
   ``p`` halved from ``stability_degree`` until it does not: with the swing as
   deep as the final level, every threshold that holds the final level also
   fires on the swing, and the zero crossing between releases it (a permanent
   fault reported isolated, healthy, isolated).

Each residual is scaled so that a unit constant fault gives a unit DC
residual for the first fault of its row with nonzero DC gain.
"""
from __future__ import annotations

import numpy as np
import sympy as sp
from sympy.polys.domains import QQ

from codegen.fdi.bank import FDIBank, ResidualFilter
from codegen.fdi.nullspace import ResidualKernel, detectable, responds
from codegen.fdi.polymatrix import evaluate_element, is_hurwitz, poly_degree


class SynthesisError(ValueError):
    """A specification row that no proper stable residual filter achieves."""


DEFAULT_STABILITY_DEGREE = 1  # rad/s: default filter pole at s = -1 when no natural pole fits
#: deepest wrong-way swing of a detected fault's step response, as a share of
#: its final value, that the default coprime factor allows (half the final
#: level is where the derived thresholds sit; a quarter leaves room)
INVERSE_RESPONSE = 0.25


def require_proper(model, what):
    """SynthesisError unless [Gu Gd Gf] is proper (no polynomial part)."""
    if not model.is_proper:
        raise SynthesisError(
            f"{model.name}: {what} needs a proper plant, but [Gu Gd Gf] has a polynomial part "
            f"of degree {len(model.feedthrough)} (an improper descriptor or transfer matrix); "
            "the exact synthesis handles improper models")


def _normalise_spec(model, spec):
    rows = np.atleast_2d(np.asarray(spec, dtype=int))
    if rows.shape[1] != model.mf:
        raise SynthesisError(f"spec has {rows.shape[1]} columns but model {model.name!r} "
                             f"has {model.mf} faults {model.fault_names}")
    if not np.isin(rows, (0, 1)).all():
        raise SynthesisError("spec entries must be 0 or 1")
    for i, row in enumerate(rows):
        if not row.any():
            raise SynthesisError(f"spec row {i} is all zeros: a residual must detect some fault")
    return rows


def synthesize(model, spec, poles=None, *, freqs=(0,), stability_degree=DEFAULT_STABILITY_DEGREE,
               names=None):
    """Solve the EFDIP for every row of ``spec`` (0/1, one column per fault).

    ``poles``: None, one list for the whole bank, or one list per row.
    Each filter takes the first ``order`` poles of its list (its least
    order; a complex pole brings its conjugate, and when one pole is left
    to place the next real one of the list is used), so one list serves
    rows of mixed orders; complex poles must come in conjugate pairs.
    ``freqs``: frequencies (rad/s) where the residual must respond to
    each fault of its row (strong detection; default DC); None asks only
    for a nonzero response (weak). Returns an :class:`FDIBank`.
    Raises :class:`SynthesisError` when a row cannot be achieved or a
    pole list cannot serve it.
    """
    rows = _normalise_spec(model, spec)
    per_row = _poles_per_row(poles, len(rows))
    filters = []
    for i, row in enumerate(rows):
        name = names[i] if names else _default_name(model, row)
        filters.append(_synthesize_row(model, tuple(int(x) for x in row), per_row[i],
                                       None if freqs is None else tuple(freqs), stability_degree,
                                       name, row_index=i))
    return FDIBank(tuple(filters), name=model.name)


def _default_name(model, row):
    return "r_" + "_".join(f for f, x in zip(model.fault_names, row) if x)


def _poles_per_row(poles, n):
    """One checked list of pole units per row (see :func:`_pole_units`)."""
    if poles is None:
        return [None] * n
    poles = list(poles)
    if poles and all(isinstance(p, (list, tuple)) for p in poles):
        if len(poles) != n:
            raise SynthesisError(f"{len(poles)} pole lists for {n} spec rows")
        return [_pole_units(p, f"poles[{i}]") for i, p in enumerate(poles)]
    units = _pole_units(poles, "poles")
    return [units] * n


def _exact_pole(p, where):
    try:
        if isinstance(p, str):                   # "-1+2j": read as a complex literal, never sympified
            p = complex(p.replace(" ", "").replace("i", "j"))
        z = complex(sp.N(sp.sympify(p, strict=True)))
    except (TypeError, ValueError, sp.SympifyError):
        raise SynthesisError(f"{where}: {p!r} is not a number") from None
    if not (np.isfinite(z.real) and np.isfinite(z.imag)):
        raise SynthesisError(f"{where}: {p!r} is not finite")
    re, im = (sp.nsimplify(x, rational=True) for x in (z.real, z.imag))
    if re >= 0:
        raise SynthesisError(f"{where}: pole {p!r} is not in the open left half-plane")
    return re, im


def _pole_units(poles, where):
    """The list as units in order: ``((a, 0), 1)`` for a real pole ``a``,
    ``((a, b), 2)`` with ``b > 0`` for the pair ``a +- bi`` (exact
    rationals), placed where its first member stands. A complex pole's mate
    is the next unpaired entry equal to its conjugate; a complex pole
    without one is an error (it would give complex filter coefficients)."""
    exact = [_exact_pole(p, f"{where}[{k}]") for k, p in enumerate(poles)]
    used = [False] * len(exact)
    units = []
    for k, (re, im) in enumerate(exact):
        if used[k]:
            continue
        used[k] = True
        if im == 0:
            units.append(((re, sp.Integer(0)), 1))
            continue
        mate = next((m for m in range(len(exact)) if not used[m] and exact[m] == (re, -im)), None)
        if mate is None:
            raise SynthesisError(f"{where}: complex pole {poles[k]!r} has no conjugate "
                                 f"{complex(re, -im)!r} in {list(poles)}: complex poles must come "
                                 "in conjugate pairs (real filter coefficients)")
        used[mate] = True
        units.append(((re, abs(im)), 2))
    return tuple(units)


def _units_text(units):
    parts = []
    for (re, im), size in units:
        parts += [f"{float(re):g}"] if size == 1 else [f"{float(re):g}{sign}{float(im):g}j"
                                                       for sign in "+-"]
    return "[" + ", ".join(parts) + "]"


def _first_poles(units, degree, name, row_index):
    """Monic denominator factors for the first ``degree`` poles of the units:
    in list order, a pair only where two poles are left to place."""
    chosen, left = [], degree
    for (re, im), size in units:
        if left == 0:
            break
        if size <= left:
            chosen.append((re, im, size))
            left -= size
    if left:
        given = sum(size for _, size in units)
        why = (f"{given} given" if given < degree else
               f"its real poles and conjugate pairs cannot make exactly {degree}: add a real pole")
        raise SynthesisError(f"{name} (spec row {row_index}): least order {degree}, needs "
                             f"{degree} poles from {_units_text(units)} ({why})")
    return chosen


def explain_infeasible(model, detect, decouple, freqs):
    """Words for why a row fails: which detected fault no decoupling filter sees."""
    kernel = ResidualKernel(model, detect, decouple, numeric=True)
    bound = model.degree_bound
    blocked = [model.fault_names[j] for j in detect
               if not detectable(kernel, j, freqs, bound)]
    what = ["controls " + ", ".join(s.name for s in model.controls)] if model.mu else []
    what += ["disturbances " + ", ".join(s.name for s in model.disturbances)] if model.md else []
    what += ["faults " + ", ".join(model.fault_names[j] for j in decouple)] if decouple else []
    how = "has zero gain at " + ", ".join(f"w = {w} rad/s" for w in freqs) if freqs else "is blind to it"
    return blocked, (f"cannot detect {', '.join(blocked)} while decoupling {'; '.join(what) or 'nothing'}: "
                     f"every proper residual filter that decouples those {how}")


def least_degree(model, numeric, row, freqs):
    """Least degree of a kernel vector (of the QQ kernel ``numeric`` for
    ``row``) responding to every detected fault; SynthesisError with the
    reason when none of degree <= n does."""
    detect = [j for j, x in enumerate(row) if x]
    for delta in range(model.degree_bound + 1):
        if all(detectable(numeric, j, freqs, delta) for j in detect):
            return delta
    decouple = [j for j, x in enumerate(row) if not x]
    _, message = explain_infeasible(model, detect, decouple, freqs)
    raise SynthesisError(f"{model.name}: spec row {list(row)} over {model.fault_names}: {message}")


def _synthesize_row(model, row, poles, freqs, stability_degree, name, row_index=0):
    detect = [j for j, x in enumerate(row) if x]
    decouple = [j for j, x in enumerate(row) if not x]
    numeric = ResidualKernel(model, detect, decouple, numeric=True)
    degree = least_degree(model, numeric, row, freqs)
    symbolic = numeric if model.domain == numeric.domain else ResidualKernel(
        model, detect, decouple, numeric=False)
    polys = _choose_vector(symbolic, degree, detect, freqs, model)
    return _make_filter(model, symbolic, polys, degree, row, detect, poles, freqs,
                        stability_degree, name, row_index)


def _combinations(basis, dom):
    """Candidate kernel vectors: each basis vector, then integer combinations."""
    yield from basis
    k = len(basis)
    for weights in ([1] * k, list(range(1, k + 1)), [(-1) ** i * (i + 2) for i in range(k)]):
        yield [[sum((dom.convert(w) * v[i][e] for w, v in zip(weights, basis)), dom.zero)
                for e in range(len(basis[0][0]))] for i in range(len(basis[0]))]


def _choose_vector(kernel, degree, detect, freqs, model):
    """A kernel vector of the least degree that responds to every detected
    fault, symbolically and at the configured values; one with a natural
    Hurwitz entry of full degree is preferred."""
    dom = kernel.domain
    values = model.generic_values()
    numeric = lambda coeffs: [evaluate_element(dom, c, values) for c in coeffs]
    good = []
    for vec in _combinations(kernel.basis(degree), dom):
        vy, vu, z = kernel.residual_polynomials(vec)
        ok = all(responds(zj, freqs, dom) for zj in z)
        if ok and dom != QQ:
            ok = all(responds(numeric(zj), freqs, QQ) for zj in z)
        if ok:
            if _natural_entry(vy + vu, degree, dom, values) is not None:
                return vy, vu, z
            good.append((vy, vu, z))
    if not good:
        raise SynthesisError(f"{model.name}: no candidate vector found at degree {degree} "
                             "(parameter values make the generic solution degenerate)")
    return good[0]


def _natural_entry(entries, degree, dom, values):
    """Index of a filter entry of full degree whose roots all lie in the open
    left half-plane (exact Routh test at ``values``: a root on the imaginary
    axis is not stable), else None."""
    if degree == 0:
        return None
    for e, coeffs in enumerate(entries):
        if poly_degree(coeffs, dom.zero) != degree:
            continue
        if is_hurwitz([evaluate_element(dom, c, values) for c in coeffs][::-1]):
            return e
    return None


def inverse_response(num, den):
    """Deepest wrong-way swing of the step response of ``num(s)/den(s)``
    (descending float coefficients, ``den`` Hurwitz) as a share of its final
    value: ``max(0, -min y(t) / y(inf))``; 0 for a zero DC gain or no zero in
    the right half-plane (a minimum-phase response does not start the wrong way)."""
    from scipy.signal import step

    num, den = np.trim_zeros(np.asarray(num, float), "f"), np.asarray(den, float)
    final = num[-1] / den[-1] if num.size and den[-1] else 0.0
    if not final or num.size < 2 or not (np.roots(num).real > 0).any():
        return 0.0
    slow = min(-np.roots(den).real)
    _, y = step((num, den), T=np.linspace(0, 12 / slow, 4000))
    return max(0.0, float(-(y / final).min()))


def _limit_inverse_response(d, z_list, dom, values, model, stability_degree, degree):
    """``d``, or ``(s + p)^degree`` with ``p`` halved from ``stability_degree``
    until no detected fault's ``z_j / d`` swings the wrong way by more than
    :data:`INVERSE_RESPONSE` (module docstring); ``d`` unchanged when no ``p``
    down to ``stability_degree / 2^20`` does."""
    s = model.s
    subs = dict(zip(model.symbols, values))
    zs = [[float(evaluate_element(dom, c, values)) for c in zj][::-1] for zj in z_list]
    worst = lambda den: max((inverse_response(z, den) for z in zs), default=0.0)
    coeffs = lambda e: [float(c.subs(subs)) for c in sp.Poly(e, s).all_coeffs()]
    if worst(coeffs(d)) <= INVERSE_RESPONSE:
        return d
    p = sp.nsimplify(stability_degree)
    for _ in range(20):
        p /= 2
        slowed = sp.expand((s + p) ** degree)
        if worst(coeffs(slowed)) <= INVERSE_RESPONSE:
            return slowed
    return d


def _make_filter(model, kernel, polys, degree, row, detect, poles, freqs, stability_degree, name,
                 row_index=0):
    dom = kernel.domain
    s = model.s
    values = model.generic_values()
    vy, vu, z_list = polys
    to_expr = lambda coeffs: sp.Add(*[dom.to_sympy(c) * s**k for k, c in enumerate(coeffs)])
    entries = [to_expr(c) for c in vy + vu]
    z = {j: to_expr(zj) for j, zj in zip(detect, z_list)}
    natural = None if poles is not None else _natural_entry(vy + vu, degree, dom, values)
    if poles is not None:
        factors = [s - re if size == 1 else (s - re) ** 2 + im ** 2
                   for re, im, size in _first_poles(poles, degree, name, row_index)]
        d = sp.expand(sp.Mul(*factors))
    elif natural is not None:
        d = entries[natural]
    else:
        d = sp.expand((s + stability_degree) ** degree)
    if poles is None and degree:
        d = _limit_inverse_response(d, z_list, dom, values, model,
                                    stability_degree, degree)
    d_poly = sp.Poly(d, s)
    lead = d_poly.LC()
    # DC normalisation: the first detected fault with nonzero DC gain gets Rf(0) = 1
    scale = 1 / lead
    d0 = d_poly.eval(0) / lead
    for j in detect:
        zj0 = sp.cancel(z[j].subs(s, 0))
        if zj0 != 0:
            scale = sp.cancel(d0 / zj0)
            break
    simplify = lambda e: sp.factor(sp.cancel(e))
    coeffs = lambda expr: tuple(simplify(c) for c in sp.Poly(sp.expand(expr), s).all_coeffs())
    den = tuple(simplify(c / lead) for c in d_poly.all_coeffs())
    nums = tuple(coeffs(e * scale) if e != 0 else (sp.Integer(0),) for e in entries)
    fnums = tuple(coeffs(z[j] * scale) if j in z and z[j] != 0 else (sp.Integer(0),)
                  for j in range(model.mf))
    return ResidualFilter(name=name, model=model, spec=row, inputs=tuple(model.filter_inputs),
                          numerators=nums, denominator=den, fault_numerators=fnums,
                          order=len(den) - 1, s=s)
