"""FDI analysis: achievable fault signatures, the signature of a residual
bank (Eq. 8), detectability/isolability reports, and the decision table
(Table 2) of a bank.

All checks are exact: rank and kernel computations over QQ at the model's
parameter values (configured, or seeded random positive rationals for
parameters without a value, which gives the generic answer).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import sympy as sp

from codegen.fdi.nullspace import ResidualKernel, detectable, fault_subspaces


def _freqs(freqs):
    return None if freqs is None else tuple(freqs)


def _row_order(mf):
    """Candidate rows: fewest ones first, then in descending binary order."""
    rows = [r for r in itertools.product((1, 0), repeat=mf) if any(r)]
    return sorted(rows, key=lambda r: (sum(r), [-x for x in r]))


def achievable_specs(model, freqs=(0,), *, method="closure"):
    """All achievable fault signature rows of ``model`` as an int array
    (one row per achievable signature, one column per fault), fewest ones
    first, then in descending binary order.

    A row is achievable when some proper stable filter decouples u, d and
    the faults marked 0 and responds to every fault marked 1; with
    ``freqs`` (rad/s, default DC) the response must be nonzero at every
    frequency given (strong: no -1 in the sense of Eq. 8); ``freqs=None``
    asks only for a nonzero transfer (weak).

    ``method="closure"`` searches the decoupled sets (see
    :func:`_closed_decoupling_sets`): its cost grows with the number of
    achievable rows, not with 2^mf; ``"enumerate"`` tries every row (the
    reference the tests compare against). Both are exact and agree.
    """
    freqs = _freqs(freqs)
    if method == "enumerate":
        rows = _enumerate_rows(model, freqs)
    elif method == "closure":
        everything = frozenset(range(model.mf))
        rows = [tuple(0 if j in D else 1 for j in range(model.mf))
                for D in _closed_decoupling_sets(model, freqs) if D != everything]
        rows.sort(key=lambda r: (sum(r), [-x for x in r]))
    else:
        raise ValueError(f"achievable_specs: method {method!r} is not 'closure' or 'enumerate'")
    return np.array(rows, dtype=int).reshape(len(rows), model.mf)


def _enumerate_rows(model, freqs):
    """Every 0/1 row in turn, each fault checked on the row's own kernel."""
    memo = {}
    rows = []
    bound = model.degree_bound
    for row in _row_order(model.mf):
        detect = [j for j, x in enumerate(row) if x]
        decouple = tuple(j for j, x in enumerate(row) if not x)
        kernel = None
        ok = True
        for j in detect:
            key = (j, decouple)
            if key not in memo:
                # monotone: detectable while decoupling a superset => detectable here
                if any(v and k[0] == j and set(decouple) <= set(k[1]) for k, v in memo.items()):
                    memo[key] = True
                elif any(not v and k[0] == j and set(k[1]) <= set(decouple) for k, v in memo.items()):
                    memo[key] = False
                else:
                    kernel = kernel or ResidualKernel(model, detect, decouple, numeric=True)
                    memo[key] = detectable(kernel, j, freqs, bound)
            if not memo[key]:
                ok = False
                break
        if ok:
            rows.append(row)
    return rows


def _closed_decoupling_sets(model, freqs):
    """The decoupled sets D whose row (1 outside D) is achievable.

    With U(D) the faults outside D that no filter decoupling D detects,
    row ``F - D`` is achievable iff U(D) is empty. Decoupling more faults
    only shrinks the kernel, so U is monotone and ``c(D) = D + U(D)``,
    iterated to a fixed point, is a closure operator whose closed sets are
    exactly the achievable rows' D. Every closed set is reached from the
    closure of the empty set by adding one fault and closing again (a
    closed Y above closed X contains c(X + e) for each e in Y - X), so the
    search visits each closed set once, trying each fault not in it:
    about (achievable rows) x mf closures instead of 2^mf rows.

    Each closure works in coordinates of the kernel decoupling u and d
    (:func:`fault_subspaces`): decoupling fault e is the quotient by the
    span of its block, exact over the integers; a fault is undetectable
    when one of its probe groups vanishes in the quotient.
    """
    blocks, probes = fault_subspaces(model, freqs)
    start = _close(frozenset(), {j: (blocks[j], probes[j]) for j in range(model.mf)}, ())
    seen = {start[0]}
    stack = [start]
    while stack:
        closed, state = stack.pop()
        yield closed
        for e in sorted(state):
            child = _close(closed, state, (e,))
            if child[0] not in seen:
                seen.add(child[0])
                stack.append(child)


def _close(decoupled, state, extra):
    """Decouple ``extra`` from ``state`` (fault -> (block, probe groups) in the
    current quotient), then every fault that became undetectable, until none
    does. Returns (the closed set, the state of the faults left)."""
    decoupled = set(decoupled)
    todo = list(extra)
    while True:
        for e in todo:
            echelon = _echelon(state[e][0])
            decoupled.add(e)
            state = {j: ([v for v in (_quotient(v, echelon) for v in block) if any(v)],
                         [[_quotient(v, echelon) for v in g] for g in groups])
                     for j, (block, groups) in state.items() if j != e}
        todo = [j for j, (_, groups) in state.items()
                if any(not any(any(v) for v in g) for g in groups)]
        if not todo:
            return frozenset(decoupled), state


def _echelon(vectors):
    """Reduced echelon rows ``(pivot, row)`` of the integer vectors' span
    (each row zero at the other rows' pivots), fraction-free."""
    rows = []
    for v in vectors:
        v = _reduce(v, rows)
        pivot = next((i for i, x in enumerate(v) if x), None)
        if pivot is None:
            continue
        rows = [(p, _primitive([v[pivot] * x - r[pivot] * y for x, y in zip(r, v)]))
                if r[pivot] else (p, r) for p, r in rows]
        rows.append((pivot, v))
    return rows


def _reduce(v, rows):
    for p, r in rows:
        if v[p]:
            v = _primitive([r[p] * x - v[p] * y for x, y in zip(v, r)])
    return v


def _quotient(v, echelon):
    """``v`` modulo the echelon's span, the pivot coordinates dropped."""
    v = _reduce(v, echelon)
    pivots = {p for p, _ in echelon}
    return [x for i, x in enumerate(v) if i not in pivots]


def _primitive(v):
    from math import gcd

    g = gcd(*v)
    return [x // g for x in v] if g > 1 else v


def signature_entry(numerator, s, freqs=(0,), values=None):
    """Eq. (8) entry of a transfer function num(s)/den(s) with a stable den:
    0 if identically zero, 1 if nonzero at every frequency of ``freqs``,
    -1 if nonzero but zero at some frequency of ``freqs``. Checked
    symbolically and, when ``values`` (substitutions) are given, there too."""
    num = sp.expand(sp.sympify(numerator, strict=True))
    if num == 0 or (values and sp.expand(num.subs(values)) == 0):
        return 0
    if freqs is None:
        return 1
    for w in freqs:
        at = sp.expand(num.subs(s, sp.I * sp.nsimplify(w, rational=True)))
        if sp.simplify(at) == 0 or (values and sp.simplify(at.subs(values)) == 0):
            return -1
    return 1


def fault_signature(bank, freqs=(0,)):
    """Fault signature matrix of a bank per Eq. (8): rows are residuals,
    columns the faults (by name, first-seen order across the bank's
    models); entries 1, 0, -1."""
    faults = []
    for f in bank:
        faults += [n for n in f.model.fault_names if n not in faults]
    out = np.zeros((len(bank), len(faults)), dtype=int)
    for i, filt in enumerate(bank):
        vals = filt.model.configured_subs()
        for j, name in enumerate(filt.model.fault_names):
            num = sp.Poly(filt.fault_numerators[j], filt.s).as_expr()
            out[i, faults.index(name)] = signature_entry(num, filt.s, _freqs(freqs), vals)
    return out


@dataclass(frozen=True)
class DecisionTable:
    """Faulty measurement (or modelled fault) -> response of each residual.

    ``entries[k][i]``: 1 residual i responds (steady), -1 only transiently,
    0 not at all, to fault ``faults[k]``.
    """

    faults: tuple
    residuals: tuple
    entries: np.ndarray
    notes: tuple
    modelled: tuple  # per fault: True if a synthesis model carries it (False: assumed healthy)

    @property
    def isolation(self):
        """'strong', 'weak' (one fault at a time) or 'incomplete', over the modelled faults."""
        fires = (self.entries == 1)[np.array(self.modelled, dtype=bool)]
        if any(not row.any() for row in fires) or len({tuple(r) for r in fires}) < len(fires):
            return "incomplete"
        for k, row in enumerate(fires):
            others = np.delete(fires, k, axis=0)
            private = row & ~others.any(axis=0) if len(others) else row
            if not private.any():
                return "weak"
        return "strong"

    def isolate(self, fired):
        """The fault whose steady signature equals the fired pattern, else None."""
        fired = np.asarray(fired, dtype=bool)
        hits = [f for f, row in zip(self.faults, self.entries == 1) if (row == fired).all()]
        return hits[0] if len(hits) == 1 else None

    def format(self):
        sym = {1: "!= 0", -1: "transient", 0: "= 0"}
        width = max(len(f) for f in self.faults + ("faulty measurement",)) + 2
        cols = [max(len(r), 9) for r in self.residuals]
        head = "faulty measurement".ljust(width) + "  ".join(r.ljust(c) for r, c in zip(self.residuals, cols))
        lines = [head, "-" * len(head)]
        for f, row in zip(self.faults, self.entries):
            lines.append(f.ljust(width) + "  ".join(sym[int(e)].ljust(c) for e, c in zip(row, cols)))
        lines.append(f"isolation: {self.isolation}")
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)


def decision_table(bank, freqs=(0,)):
    """Table 2 for a bank: for every physical sensor feeding the bank (an
    additive fault on its reading, propagated through each signal's
    ``source_tf``) and every modelled fault that is not a sensor fault,
    which residuals respond (Eq. 8 entries at ``freqs``)."""
    freqs = _freqs(freqs)
    sensors = {}  # sensor name -> label
    covered = set()  # sensors that some model carries a fault on (directly or on a derived signal)
    modelled = []
    for filt in bank:
        m = filt.model
        for sig in m.outputs:
            sensors.setdefault(sig.sensor, sig.sensor)
        for j, name in enumerate(m.fault_names):
            k = m.sensor_fault_output(name)
            if k is None:
                if name not in modelled:
                    modelled.append(name)
                continue
            covered.add(m.outputs[k].sensor)
            if m.outputs[k].source is None:
                sensors[m.outputs[k].name] = f"{m.outputs[k].name} ({name})"
    rows, labels = [], []
    for sensor, label in sensors.items():
        row = []
        for filt in bank:
            s = filt.s
            den = sp.Poly(filt.denominator, s).as_expr()
            total = 0
            for sig in filt.model.outputs:
                if sig.sensor == sensor:
                    k = filt.inputs.index(sig.name)
                    total += sp.Poly(filt.numerators[k], s).as_expr() / den * sig.source_tf
            num = sp.fraction(sp.cancel(sp.together(total)))[0] if total != 0 else 0
            row.append(signature_entry(num, s, freqs, filt.model.configured_subs()))
        rows.append(row)
        labels.append(label)
    notes = []
    for name in modelled:
        row = []
        for filt in bank:
            if name in filt.model.fault_names:
                j = filt.model.fault_index(name)
                num = sp.Poly(filt.fault_numerators[j], filt.s).as_expr()
                row.append(signature_entry(num, filt.s, freqs, filt.model.configured_subs()))
            else:
                row.append(0)
                notes.append(f"{name} is not in the model of {filt.name}; taken as not reaching it")
        rows.append(row)
        labels.append(name)
    flags = tuple(s in covered for s in sensors) + (True,) * len(modelled)
    table = DecisionTable(tuple(labels), tuple(f.name for f in bank), np.array(rows, dtype=int),
                          (), flags)
    notes += _isolation_notes(table)
    return DecisionTable(table.faults, table.residuals, table.entries, tuple(notes), flags)


def _isolation_notes(table):
    notes = []
    fires = table.entries == 1
    for f, row, full in zip(table.faults, fires, table.entries):
        if not row.any():
            how = "only transiently" if (full == -1).any() else "at all"
            notes.append(f"a fault on {f} does not fire any residual {how}: not detectable by this bank")
    seen = {}
    for f, row in zip(table.faults, fires):
        seen.setdefault(tuple(row), []).append(f)
    for group in seen.values():
        if len(group) > 1 and any(group):
            notes.append(f"{', '.join(group)} fire the same residuals: not isolable from each other")
    for f, row, flag in zip(table.faults, fires, table.modelled):
        if not flag and row.any():
            fired = ", ".join(r for r, x in zip(table.residuals, row) if x)
            notes.append(f"{f} is taken as healthy by the synthesis models; a fault on it fires "
                         f"{fired} (Remark 1: when every residual fires, suspect it)")
    if table.isolation == "weak":
        notes.append("isolation is weak: the table identifies one fault at a time; two "
                     "simultaneous faults fire a pattern that no single fault explains")
    return notes


@dataclass(frozen=True)
class Performance:
    """Performance of one residual ``r = Rf f + Rw w`` (numeric, at the
    model's parameter values).

    ``beta``: H- index of the detected faults, ``min_j ||Rf_j||_inf`` (with
    ``freqs``: ``min_j min_w |Rf_j(iw)|``); ``fault_gains``: per detected
    fault, that norm; ``gamma``: H-inf norm of the rest, ``||[Rf_0 Rw]||_inf``
    over all frequencies (Rf_0: the decoupled faults, zero for an exact
    filter); ``gap = beta / gamma`` (inf without noise); ``scond = beta /
    max_j`` (fault sensitivity condition, 1 when all detected faults are
    equally visible). Units: residual per unit fault / noise input.
    """

    name: str
    beta: float
    gamma: float
    gap: float
    scond: float
    fault_gains: dict
    noise_gains: dict


def performance(bank, freqs=None, values=None):
    """Fault sensitivity and fault-to-noise gap of every residual of a bank
    (the definitions of Varga 2017 and FaultDetectionTools.jl ``fdif2ngap``,
    ``fdiscond``); a list of :class:`Performance`. ``freqs`` (rad/s) limits
    the fault side to those frequencies; None takes the whole axis (exact
    peaks: the critical points of ``|H(iw)|^2``). Evaluated at ``values``
    (dict name -> number), else the configured values (seeded generic ones
    for parameters without a value)."""
    out = []
    for filt in bank:
        m = filt.model
        subs = m.generic_subs()
        if values:
            by_name = {str(k): k for k in m.parameters}
            subs.update({by_name.get(str(k), k): sp.nsimplify(v) for k, v in values.items()})
        s = filt.s
        num = lambda coeffs: np.array([float(sp.sympify(c, strict=True).subs(subs)) for c in coeffs])
        den = num(filt.denominator)
        gains = {}
        for j, name in enumerate(m.fault_names):
            gains[name] = _gain(num(filt.fault_numerators[j]), den, freqs)
        noise = {}
        for k, name in enumerate(m.noise_names):
            n_w, d_w = (sp.Poly(sp.expand(e.subs(subs)), s) for e in sp.fraction(filt.Rw[0, k]))
            noise[name] = _gain(np.array([float(c) for c in n_w.all_coeffs()]),
                                np.array([float(c) for c in d_w.all_coeffs()]), None)
        detected = {f: g for f, g, x in zip(m.fault_names, gains.values(), filt.spec) if x}
        beta = min(detected.values()) if detected else 0.0
        gamma = _stacked_norm(filt, subs)
        top = max(detected.values(), default=0.0)
        out.append(Performance(filt.name, beta, gamma, beta / gamma if gamma else float("inf"),
                               beta / top if top else 0.0, detected, noise))
    return out


def _abs2(coeffs):
    """``|c(iw)|^2`` as a polynomial in ``x = w^2`` (numpy, descending), for
    real descending coefficients ``c``."""
    a = np.asarray(coeffs, dtype=float)[::-1] * (1j ** np.arange(len(coeffs)))
    prod = np.convolve(a, np.conj(a)).real  # ascending in w; odd powers cancel
    return prod[0::2][::-1]


def _peak(P, Q):
    """``sup_{x >= 0} P(x)/Q(x)`` for polynomials with Q > 0 on x >= 0."""
    P, Q = np.trim_zeros(P, "f"), np.trim_zeros(Q, "f")
    if len(P) == 0:
        return 0.0
    scale_p, scale_q = np.max(np.abs(P)), np.max(np.abs(Q))  # exact coefficients can be huge
    return float(_peak_scaled(P / scale_p, Q / scale_q) * (scale_p / scale_q))


def _peak_scaled(P, Q):
    crit = np.roots(np.polysub(np.polymul(np.polyder(P), Q), np.polymul(P, np.polyder(Q)))) \
        if len(P) + len(Q) > 2 else np.array([])
    xs = [0.0] + [z.real for z in crit if abs(z.imag) <= 1e-9 * max(1.0, abs(z)) and z.real > 0]
    best = max(np.polyval(P, x) / np.polyval(Q, x) for x in xs)
    if len(P) == len(Q):
        best = max(best, P[0] / Q[0])
    return float(best)


def _gain(num, den, freqs):
    """``||num/den||_inf`` (freqs None) or ``min_w |num/den(iw)|`` over freqs."""
    if freqs is None:
        scale = np.max(np.abs(den))
        return float(np.sqrt(_peak(_abs2(np.asarray(num) / scale), _abs2(np.asarray(den) / scale))))
    return float(min(abs(np.polyval(num, 1j * w) / np.polyval(den, 1j * w)) for w in freqs))


def _stacked_norm(filt, subs):
    """``||[Rf_0 Rw]||_inf`` of a residual at the substitutions ``subs``."""
    s = filt.s
    parts = [sp.Poly(filt.fault_numerators[j], s).as_expr() / sp.Poly(filt.denominator, s).as_expr()
             for j, x in enumerate(filt.spec) if x == 0] + list(filt.Rw)
    return row_norm(parts, s, subs)


def row_norm(parts, s, subs=None):
    """``||[H_1 ... H_k]||_inf`` of a 1 x k row of stable rational functions of
    ``s`` (numeric once ``subs`` are applied): the peak of the sum of the
    squared gains over a common denominator, at exact critical points."""
    parts = [sp.cancel(sp.together(sp.sympify(e, strict=True).subs(subs or {}))) for e in parts]
    parts = [e for e in parts if e != 0]
    if not parts:
        return 0.0
    total_den = sp.lcm_list([sp.fraction(e)[1] for e in parts])
    D = _abs2([float(c) for c in sp.Poly(total_den, s).all_coeffs()])
    P = np.zeros(1)
    for e in parts:
        n = sp.Poly(sp.cancel(e * total_den), s)
        P = np.polyadd(P, _abs2([float(c) for c in n.all_coeffs()]))
    return float(np.sqrt(_peak(P, D)))


def detectability_report(model, freqs=(0,)):
    """Words on which faults are detectable and which pairs isolable (strong at ``freqs``)."""
    freqs = _freqs(freqs)
    specs = achievable_specs(model, freqs)
    names = model.fault_names
    kind = "strongly (at " + ", ".join(f"w = {w}" for w in freqs) + " rad/s)" if freqs else "weakly"
    lines = [f"model {model.name}: {model.p} outputs, {model.mu} controls, {model.md} disturbances, "
             f"{model.mf} faults"]
    bound = model.degree_bound
    for j, name in enumerate(names):
        kernel = ResidualKernel(model, [j], [], numeric=True)
        if detectable(kernel, j, freqs, bound):
            lines.append(f"  {name}: detectable {kind} while decoupling the controls and disturbances")
        elif detectable(kernel, j, None, bound):
            lines.append(f"  {name}: only weakly detectable: every filter that decouples the "
                         "disturbances has zero gain from it at " +
                         ", ".join(f"w = {w}" for w in freqs) + " rad/s")
        else:
            lines.append(f"  {name}: NOT detectable: every filter that decouples the "
                         "disturbances is blind to it")
    singles = {tuple(r) for r in specs if r.sum() == 1}
    eye = [tuple(int(i == j) for i in range(len(names))) for j in range(len(names))]
    if all(e in singles for e in eye):
        lines.append(f"  isolation: complete, {kind}: the identity signature is achievable "
                     "(each fault has a residual of its own)")
    for a, b in itertools.combinations(range(len(names)), 2):
        if not any(r[a] != r[b] for r in specs):
            lines.append(f"  {names[a]} and {names[b]} are not isolable from each other: "
                         "every achievable residual sees both or neither")
    return "\n".join(lines)
