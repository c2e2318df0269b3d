"""Where every coefficient row of the generated C comes from, as short text
for its comments: the continuous filter a section discretises, in the
symbols of the physics, and how its discrete taps follow.

A residual row of the synthesis is ``r = sum_x N_x(s)/D(s) x`` with
closed-form sympy coefficients of the model's parameters
(:class:`codegen.fdi.bank.ResidualFilter`); a derived signal's biquad is the
configured low-pass, a model signal's ``source_tf`` or a sensor's lag. The
text is sympy's str of each coefficient, the polynomials written in
descending powers of ``s`` (deterministic: the same design gives the same
text). A static row (``D = 1``) is its numerators themselves; otherwise the
taps are the Tustin (or ZOH) image of ``N_x/D``::

    s = K (1 - w)/(1 + w), w = z^-1, n = deg D:
    B_x(w) = N_x(s) (1 + w)^n, A(w) = D(s) (1 + w)^n,
    (b0, b1, b2) = B_x/A_0, (a1, a2) = -(A_1, A_2)/A_0   (CMSIS signs)

(:mod:`codegen.discrete.coefficients` computes the shipped numbers so).
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

#: discretisation of a section, as its comments name it
TUSTIN, ZOH, PREWARPED = "Tustin", "ZOH", "Tustin pre-warped at w_c"


@dataclass(frozen=True)
class FilterSource:
    """The continuous filter of a section, as text.

    ``numerators``: ``N_x(s)`` per input of the section (its ``inputs``);
    ``denominator``: ``D(s)``, "1" for a static row; ``method``: how the taps
    follow (:data:`TUSTIN` with the design's ``K``, :data:`ZOH`, or
    :data:`PREWARPED`: a low-pass's own ``K_c = w_c/tan(w_c T/2)``);
    ``values``: ``((name, value text), ...)`` of the names in the text that
    are not model parameters (a low-pass's ``w_c``, a lag's ``t_l``);
    ``parameters``: ``((name, value, unit), ...)`` of the model parameters in
    the text (value a float, or None when not set); ``numeric``: the
    coefficients are numbers (an approximate synthesis), not expressions.
    """

    numerators: tuple
    denominator: str
    method: str = TUSTIN
    values: tuple = ()
    parameters: tuple = ()
    numeric: bool = False

    @property
    def static(self):
        return self.denominator == "1"


def _coefficient(c):
    """sympy's str of one coefficient, floats (a numeric row) to 6 digits."""
    c = sp.sympify(c, strict=True)
    floats = c.atoms(sp.Float)
    if floats:
        c = c.xreplace({f: sp.Float(f, 6) for f in floats})
    return sp.sstr(c)


def polynomial_text(coefficients, s="s"):
    """``"s**2 + ((K_p + R_m)/L_m)*s + K_i/L_m"``: a polynomial from its
    descending coefficients (sympy), leading zeros dropped; a coefficient that
    is not a single name or number is bracketed before a power of ``s``."""
    coefficients = [sp.sympify(c, strict=True) for c in coefficients]
    while len(coefficients) > 1 and coefficients[0] == 0:
        coefficients = coefficients[1:]
    n = len(coefficients) - 1
    parts = []
    for k, c in enumerate(coefficients):
        power = n - k
        if c == 0:
            continue
        negative = c.could_extract_minus_sign()
        mag = -c if negative else c
        if power == 0:
            term = _coefficient(mag)
        else:
            sv = s if power == 1 else f"{s}**{power}"
            text = _coefficient(mag)
            term = sv if mag == 1 else (f"{text}*{sv}" if mag.is_Atom else f"({text})*{sv}")
        parts.append(("-" if negative else "+", term))
    if not parts:
        return "0"
    first_sign, first = parts[0]
    return (("-" if first_sign == "-" else "") + first
            + "".join(f" {sign} {term}" for sign, term in parts[1:]))


def _parameters(exprs, s, parameters):
    """``((name, value, unit), ...)`` of the names in ``exprs`` but ``s``,
    sorted, from ``parameters`` ({Symbol: Parameter or value})."""
    names = {x for e in exprs for x in sp.sympify(e, strict=True).free_symbols} - {s}
    out = []
    for sym in sorted(names, key=str):
        par = parameters.get(sym)
        value = getattr(par, "value", par)
        out.append((str(sym), None if value is None else float(value), getattr(par, "unit", "")))
    return tuple(out)


def _method(method):
    return TUSTIN if method == "tustin" else ZOH


def residual_source(filt, keep, method):
    """The :class:`FilterSource` of a residual filter over its used inputs
    ``keep`` (indices into ``filt.inputs``)."""
    nums = [filt.numerators[k] for k in keep]
    den = list(filt.denominator)
    exprs = den + [c for n in nums for c in n]
    return FilterSource(tuple(polynomial_text(n) for n in nums), polynomial_text(den), _method(method), (),
                        _parameters(exprs, filt.s, filt.model.parameters), not getattr(filt, "closed_form", True))


def transfer_source(expr, s, parameters, method):
    """The :class:`FilterSource` of a SISO transfer function ``expr(s)`` (a
    model signal's ``source_tf``), monic, its parameters ({Symbol: value}) by name."""
    num, den = sp.fraction(sp.cancel(sp.together(sp.sympify(expr, strict=True))))
    num_p, den_p = sp.Poly(num, s), sp.Poly(den, s)
    lead = den_p.LC()
    nums = [sp.cancel(c / lead) for c in num_p.all_coeffs()]
    dens = [sp.cancel(c / lead) for c in den_p.all_coeffs()]
    return FilterSource((polynomial_text(nums),), polynomial_text(dens), _method(method), (),
                        _parameters(nums + dens, s, parameters))


def lowpass_source(fc_hz, q):
    """The configured analog low-pass ``w_c^2/(s^2 + (w_c/q) s + w_c^2)``."""
    return FilterSource(("w_c**2",), "s**2 + (w_c/q)*s + w_c**2", PREWARPED,
                        (("w_c", f"2 pi x {float(fc_hz):g} Hz"), ("q", f"{float(q):g}")))


def lag_source(lag_s, delay_s, method):
    """A sensor's lag and Pade delay ``(1 - s t_d/2)/((1 + s t_l)(1 + s t_d/2))``."""
    return FilterSource(("1 - (t_d/2)*s",), "(1 + t_l*s)*(1 + (t_d/2)*s)", _method(method),
                        (("t_l", f"{float(lag_s):g} s"), ("t_d", f"{float(delay_s):g} s")))


def _how(source):
    return "numeric row" if source.numeric else source.method


def term_note(source, k, input_name, residual):
    """The comment of term ``k`` (input ``input_name``) of a residual's row:
    ``= -L_g`` (static) or ``= Tustin of N_theta/D_r2_MA, N_theta = ...``."""
    n = source.numerators[k]
    if source.static:
        return f"= {n}" + (" (numeric row)" if source.numeric else "")
    return f"= {_how(source)} of N_{input_name}/D_{residual}, N_{input_name} = {n}"


def denominator_note(source, residual):
    """The comment of a residual's ``{a1, a2}``: ``= Tustin of D_r = ...``."""
    if source.static:
        return f"= 0: D_{residual} = 1"
    return f"= {_how(source)} of D_{residual} = {source.denominator}"


def filter_text(source):
    """``(N)/(D), w_c = 2 pi x 50 Hz, q = 0.707107``: a derived signal's filter
    with its own names' values."""
    text = source.numerators[0] if source.static else f"({source.numerators[0]})/({source.denominator})"
    if source.values:
        text += ", " + ", ".join(f"{n} = {v}" for n, v in source.values)
    return text


def filter_label(d):
    """The name a derived signal's filter goes by in the C comments: ``LP``
    (the analog low-pass and its alignment copies), ``D_beta`` (the beta
    sensor's dynamics), ``F_theta_dot_f`` (a model signal's ``source_tf``)."""
    if d.role in ("prefilter", "alignment"):
        return "LP"
    if d.role == "sensor_alignment":
        return "D_" + d.name.rsplit("_as_", 1)[-1]
    return "F_" + d.name


def derived_filters(chain):
    """``[(label, text)]`` of the distinct filters of a chain's derived signals,
    in chain order (a label whose filter differs from an earlier one of the
    same label gets a numeric suffix); :func:`derived_notes` names them."""
    out, seen = [], {}
    for d in chain.derived:
        src = getattr(d.section, "symbolic", None)
        if d.role == "map" or src is None:
            continue
        label, text = _labelled(d, src, seen)
        if (label, text) not in out:
            out.append((label, text))
    return out


def _labelled(d, src, seen):
    base, text = filter_label(d), filter_text(src)
    label, k = base, 1
    while seen.setdefault(label, text) != text:
        k += 1
        label = f"{base}_{k}"
    return label, text


def tustin_text(sample_time, prewarp_hz=0.0):
    """How the residuals' ``K`` follows from the sample time: ``K = 2/T, T =
    0.001 s``, or pre-warped at ``f_p``."""
    T = f"T = {float(sample_time)!r} s"
    if prewarp_hz:
        return f"K = w_p/tan(w_p T/2), w_p = 2 pi x {float(prewarp_hz):g} Hz, {T}"
    return f"K = 2/T, {T}"


def parameter_lines(sources, width=88):
    """``["J_e = 0.85 kg m^2, L_a = 0.15 m, ...", ...]``: the model parameters
    named in ``sources`` (FilterSource or None) and their values, sorted,
    wrapped at ``width`` characters."""
    seen = {}
    for src in sources:
        for name, value, unit in (src.parameters if src is not None else ()):
            seen.setdefault((name, value), unit)
    items = [f"{n} = {'unset' if v is None else repr(v)}{(' ' + u) if u and u != '-' else ''}"
             for (n, v), u in sorted(seen.items(), key=lambda kv: (kv[0][0], repr(kv[0][1])))]
    lines, line = [], ""
    for item in items:
        if line and len(line) + 2 + len(item) > width:
            lines.append(line + ",")
            line = item
        else:
            line = f"{line}, {item}" if line else item
    return lines + ([line] if line else [])


def residual_notes(section):
    """``([comment of each term], comment of the denominator)`` of a residual
    section: where its coefficients come from (codegen.discrete.provenance)."""
    src = section.symbolic
    if src is None:
        return ["= design value (no symbolic source)"] * len(section.inputs), "= design value (no symbolic source)"
    return ([check_comment(term_note(src, k, x, section.name)) for k, x in enumerate(section.inputs)],
            check_comment(denominator_note(src, section.name)))


def derived_notes(chain, maps=None):
    """The comment of each derived signal's coefficient row: its role, its
    source and the filter it discretises, by its :func:`derived_filters` label;
    an input map: its term coefficients ``c_k``, each by its expression in
    ``maps`` (:class:`codegen.discrete.input_maps.AxisMaps`) when given."""
    out, seen = [], {}
    for d in chain.derived:
        head = f"{d.role}({d.source})"
        src = getattr(d.section, "symbolic", None)
        if d.role == "map":
            text = " + ".join(f"c{k} {monomial_text(p, q)}" for k, (_, p, q) in enumerate(d.section.terms))
            terms = (maps.terms.get(d.source) if maps is not None else None) or ()
            values = ", ".join(f"c{k} = {_coefficient(c)}" for k, (c, _, _) in enumerate(terms))
            out.append(check_comment(f"{head} = x + {text}" + (f", {values}" if values else " ([fdi.input_maps])")))
        elif src is None:
            out.append(check_comment(f"{head} = design value (no symbolic source)"))
        else:
            label, _ = _labelled(d, src, seen)
            out.append(check_comment(f"{head} = {_how(src)} of {label}(s)"))
    return out


def map_expressions_text(maps):
    """``{program output name: " = expression"}`` of an axis's input-map terms
    and partner gains (:class:`codegen.discrete.input_maps.AxisMaps`; {} without)."""
    return {name: f" = {_coefficient(e)}" for name, e in (maps.extras() if maps is not None else ())}


def monomial_text(p, q):
    """``x^2 o``: the monomial ``X_p O_q`` of an input map term."""
    return " ".join(f"{v}^{k}" if k > 1 else v for v, k in (("x", p), ("o", q)) if k)


def check_comment(text):
    """``text`` unchanged if it can stand inside a C comment (no ``*/``,
    ``/*`` or trigraph ``??``), else ValueError."""
    for bad in ("*/", "/*", "??"):
        if bad in text:
            raise ValueError(f"comment text {text!r} holds {bad!r}")
    return text
