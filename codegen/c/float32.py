"""Render a :class:`~codegen.discrete.design.FirmwareDesign` into C sources through the
jinja2 templates in ``templates/``: ``fdi_<name>.h/.c``, a replay tool, a
Makefile, an application's own files (the Fly Safe sketch) and a short report.

Output is deterministic: no timestamps, dictionaries in design order, and
every float32 printed by :func:`c_float` (``%.9g``, which round-trips a
float32 exactly, with an ``f`` suffix).
"""
from __future__ import annotations

import re

import numpy as np

from codegen.c.build_rules import FLAGS
from codegen.c.common import environment
from codegen.c.update import render as render_update
from codegen.config.fdi import SharedAdaptive
from codegen.discrete.evaluation import ISOLATED, NOISE_CLIP, STATE_NAMES, noise_level, pack_status, quiet_q31
from codegen.discrete.input_maps import PARTNER_GAIN, partner_gain_slots
from codegen.discrete.provenance import (check_comment, derived_filters, derived_notes, map_expressions_text,
                                         monomial_text, parameter_lines, residual_notes, tustin_text)
from codegen.discrete.signal_chain import power_product, signal_descriptions

def c_float(value):
    """A float32 as a C literal that parses back to the same float32."""
    x = np.float32(value)
    if not np.isfinite(x):
        raise ValueError(f"non-finite coefficient {value!r}")
    text = "%.9g" % float(x)
    if not any(ch in text for ch in ".e"):
        text += ".0"
    return text + "f"


def c_identifier(text):
    """``text`` as a C identifier fragment ("beta (f2_MA)" -> "beta_f2_MA")."""
    ident = re.sub(r"\W+", "_", text).strip("_")
    return ident if ident and not ident[0].isdigit() else f"_{ident}"


def _check_uniform(design):
    """The generated kernel shares one structure across axes; only numbers differ."""
    def shape(ax):
        return (ax.chain.raw_inputs, tuple((d.name, d.source) for d in ax.chain.derived),
                tuple(sorted(ax.chain.routes.items())),
                tuple((b.name, tuple(s.name for s in b.sections), b.depends, b.logic.must, b.logic.may,
                       b.logic.faults) for b in ax.banks))
    first = shape(design.axes[0])
    for ax in design.axes[1:]:
        if shape(ax) != first:
            raise ValueError(f"axis {ax.name} differs in structure from {design.axes[0].name}; "
                             "the emitter needs the same signals and banks on every axis")


def signal_units(banks_by_axis):
    """``{signal: (unit, description)}`` of every model output and control in the banks."""
    units = {}
    for banks in banks_by_axis.values():
        for bank in banks.values():
            for f in bank:
                for sig in list(f.model.outputs) + list(f.model.controls):
                    units.setdefault(sig.name, (sig.unit, sig.description))
    return units


def monomials(terms, product):
    """C text of each term's ``X_p O_q`` over the locals ``mx``, ``mo``, with
    ``product(a, b)`` the C of one product (signal_chain.power_product's order)."""
    return [power_product("mx", "mo", p, q, product) for _, p, q in terms]


def _map_context(d, chain):
    """Template data of an input map (None for a biquad): each term's monomial
    as float C text in the references' order (signal_chain.power_product; the
    q31 emitter swaps in its own, :func:`monomials`), its text for the comment
    and the map's partner slot (None without a cross term)."""
    if d.role != "map":
        return None
    crossed = [x for x in chain.derived if x.role == "map" and x.section.cross]
    terms = d.section.terms
    text = [monomial_text(p, q) for _, p, q in terms]
    return {"monomials": monomials(terms, lambda a, b: f"({a} * {b})"),
            "cross": d.section.cross, "partner": crossed.index(d) if d.section.cross else None,
            "partner_id": f"PARTNER_SLOT_{c_identifier(d.name).upper()}" if d.section.cross else None,
            "text": " + ".join(f"c{k} {t}" for k, t in enumerate(text))}


def _partners(design, derived, sig_id):
    """Per cross-axis input map: its slot and, per axis, the other axis's
    readings with their float32 gains (the partner's median of three, or one);
    a gain the update recomputes is read from the other axis's table
    (``table_id``: its index macro after PREFIX_)."""
    slots = partner_gain_slots(design)
    out = []
    for d in (d for d in derived if d["map"] and d["map"]["cross"]):
        axes = []
        for k, ax in enumerate(design.axes):
            m = next(x.section for x in ax.chain.derived if x.name == d["name"])
            readings = []
            for j, (r, g) in enumerate(m.partner):
                slot = (d["source"], j)
                readings.append({"gain": c_float(g), "gain_text": "%.9g" % g, "name": r,
                                 "sig_id": sig_id[ax.chain.index(r)],
                                 "table_id": (f"PARTNER_{c_identifier(d['source']).upper()}_{c_identifier(r).upper()}"
                                              if slot in slots else None)})
            axes.append({"index": k, "other": 1 - k, "name": ax.name, "readings": readings,
                         "id": f"AXIS_{c_identifier(ax.name).upper()}",
                         "other_id": f"AXIS_{c_identifier(design.axes[1 - k].name).upper()}"})
        out.append(dict(d, axes=axes, median=len(axes[0]["readings"]) == 3, partner_id=d["map"]["partner_id"]))
    return out


def _partner_gain_table(design, partners):
    """``(ids, per-axis values)``: the index macro and note of every table-held
    partner gain, and each axis's values (the gains of its readings in the
    other axis's map, float32 C literals)."""
    ids, values = [], [[] for _ in design.axes]
    sources = map_expressions_text(getattr(design.axes[0], "maps", None))
    for p in partners:
        for j, r in enumerate(p["axes"][0]["readings"]):
            if r["table_id"] is None:
                continue
            source = sources.get(f"{PARTNER_GAIN}:{p['source']}:{j}", "")
            ids.append({"id": r["table_id"], "note": check_comment(f"{r['name']} in the other axis's {p['name']}{source}")})
            for a in p["axes"]:             # axis a's map reads the other axis's reading
                values[a["other"]].append(a["readings"][j]["gain"])
    return ids, values


def _order(section):
    """A section's order m: the C evaluates b0..bm of every input and a1..am.
    The taps beyond are the biquad's zero padding (structurally zero), so the
    C and the reference skip them; checked here."""
    n = section.order
    if any(c != 0 for row in section.b for c in row[n + 1:]) or any(c != 0 for c in section.a[n:]):
        raise ValueError(f"section {section.name}: a tap beyond order {n} is not zero")
    return n


def _fired(logic, mask):
    """``r1, r2``: the residuals of a bank's bit mask."""
    return ", ".join(r for i, r in enumerate(logic.residuals) if mask >> i & 1)


def _pattern_status(logic, n_patterns):
    """Bits 0-7 of the status word for every fired pattern of a bank (state,
    MULTIPLE, fault: :meth:`~codegen.discrete.evaluation.DecisionLogic.table`), with a
    note per pattern; patterns beyond the bank's residuals are unreachable."""
    n = len(logic.residuals)
    state, fault, multiple = logic.table()
    rows = []
    for p in range(n_patterns):
        if p >= 1 << n:
            rows.append({"value": "0u", "note": "unreachable", "doubt": "0u", "doubt_note": "unreachable"})
            continue
        word = int(pack_status(state[p], fault[p], 0, 0, 0, multiple[p]))
        note = STATE_NAMES[state[p]] + (f" {logic.faults[fault[p]]}" if state[p] == ISOLATED else "")
        note += ", or several faults" if multiple[p] else ""
        doubt = logic.doubt_mask(p)
        rows.append({"value": f"0x{word:02X}u", "note": f"{_fired(logic, p) or 'none'}: {note}",
                     "doubt": f"0x{doubt:02X}u", "doubt_note": _fired(logic, doubt) or "none"})
    return rows


def _check_identifiers(design):
    """Every name that becomes a C macro is distinct as a C identifier (``Y1``
    and ``y1``, or ``a b`` and ``a_b``, would define one macro twice)."""
    ax = design.axes[0]
    groups = {"axis": [a.name for a in design.axes], "reading or signal": list(ax.chain.signals),
              "residual": [s.name for b in ax.banks for s in b.sections], "bank": [b.name for b in ax.banks],
              "residual term": [f"{s.name} {sig}" for b in ax.banks for s in b.sections
                                for sig in ax.chain.routes[s.name]]}
    groups.update({f"fault of bank {b.name}": list(b.logic.faults) for b in ax.banks})
    for what, names in groups.items():
        seen = {}
        for n in names:
            key = c_identifier(n).upper()
            if key in seen and seen[key] != n:
                raise ValueError(f"{what} names {seen[key]!r} and {n!r} are the same C identifier {key}; "
                                 "rename one")
            seen[key] = n


def noise_note(noise, unit):
    """The C comment of a residual's noise level."""
    if noise is None:
        return "no noise test"
    return f"({noise.level:g} {unit or 'residual units'} rms change)^2, over {noise.window} samples"


def _adaptive_note(adaptive, chain):
    """Template data of a residual's adaptive threshold (None when fixed)."""
    if adaptive is None:
        return None
    if isinstance(adaptive, SharedAdaptive):
        return {"share": {"name": adaptive.share, "id": f"RES_{c_identifier(adaptive.share).upper()}"},
                "rate": None, "note": f"{adaptive.scale:g} x the term of {adaptive.share}"}
    note = f"gain {adaptive.gain:g}, low-pass {adaptive.lowpass_hz:g} Hz"
    rate = None
    if adaptive.rate_signal is not None:
        note += f"; rate of {adaptive.rate_signal}, gain {adaptive.rate_gain:g} s"
        rate = {"signal": adaptive.rate_signal, "sig": chain.index(adaptive.rate_signal),
                "sig_id": f"SIG_{c_identifier(adaptive.rate_signal).upper()}"}
    return {"signal": adaptive.signal, "sig": chain.index(adaptive.signal),
            "sig_id": f"SIG_{c_identifier(adaptive.signal).upper()}", "rate": rate, "share": None, "note": note}


def _adapt_row(adaptive, sample_time):
    """A residual's adaptive coefficients ``(b, a, b_r)`` (float64): the
    filter's, ``(scale, 0, 0)`` for a shared term, zeros for a fixed threshold."""
    if adaptive is None:
        return (0.0, 0.0, 0.0)
    if isinstance(adaptive, SharedAdaptive):
        return (adaptive.scale, 0.0, 0.0)
    return adaptive.coefficients(sample_time) + (adaptive.rate_coefficient(sample_time),)


def _mark_history(raw, derived, residuals):
    """Set ``history`` on each raw and derived signal: does a filter read its
    past samples (a derived section of order > 0 its source's and its own, a
    residual of order > 0 its terms', an adaptive threshold's rate term its
    rate signal's)? A signal none reads keeps no delay line."""
    past = set()
    for d in derived:
        if d["order"] > 0:
            past |= {d["src"], d["sig"]}
    for r in residuals:
        if r["feedback"] > 0:
            past |= {t["sig"] for t in r["terms"]}
        if r["adaptive"] and r["adaptive"]["rate"]:
            past.add(r["adaptive"]["rate"]["sig"])
    for j, r in enumerate(raw):
        r["history"] = j in past
    for d in derived:
        d["history"] = d["sig"] in past


def context(design, config_file="configs/fly_safe.toml", units=None, tool="generate-firmware"):
    """The template variables of a design (plain data, deterministic order);
    ``tool``: the command the generated files name as their author."""
    _check_uniform(design)
    _check_identifiers(design)
    units = units or {}
    prefix = f"fdi_{c_identifier(design.name).lower()}"
    PREFIX = prefix.upper()
    ax0 = design.axes[0]
    chain = ax0.chain
    analog = set(design.settings.analog_inputs)
    desc = signal_descriptions(chain)
    raw = []
    for name in chain.raw_inputs:
        unit, what = units.get(name, ("", ""))
        raw.append({"name": name, "NAME": c_identifier(name).upper(), "analog": name in analog,
                    "unit": unit, "unit_note": f"{unit} {what}".strip() or name, "unit_text": unit or "SI",
                    "id": f"IN_{c_identifier(name).upper()}"})
    signals = [{"NAME": c_identifier(n).upper(), "description": desc[n]} for n in chain.signals]
    sig_id = [f"SIG_{s['NAME']}" for s in signals]  # the header's index macro (after PREFIX_) of each signal
    n_raw = len(chain.raw_inputs)
    derived = [{"src": chain.index(d.source), "sig": n_raw + j, "name": d.name, "source": d.source,
                "order": 0 if d.role == "map" else _order(d.section), "src_id": sig_id[chain.index(d.source)],
                "sig_id": sig_id[n_raw + j], "id": f"DER_{signals[n_raw + j]['NAME']}",
                "role": d.role, "map": _map_context(d, chain)}
               for j, d in enumerate(chain.derived)]
    terms, residuals, banks, bank_res = [], [], [], [0]
    max_faults = max(len(b.logic.faults) for b in ax0.banks)
    max_patterns = 1 << max(len(b.sections) for b in ax0.banks)
    for b in ax0.banks:
        first = len(residuals)
        for sec, dep, order, unit, lim in zip(b.sections, b.depends, b.orders, b.units or ("",) * len(b.sections),
                                              b.limits):
            route = chain.routes[sec.name]
            mine = [{"index": len(terms) + k, "sig": chain.index(sig), "signal": sig, "sig_id": sig_id[chain.index(sig)],
                     "input": x, "id": f"TERM_{c_identifier(sec.name).upper()}_{c_identifier(sig).upper()}"}
                    for k, (sig, x) in enumerate(zip(route, sec.inputs))]
            terms.extend(mine)
            residuals.append({"NAME": c_identifier(sec.name).upper(), "name": sec.name, "bank": b.name,
                              "order": order, "feedback": _order(sec), "depends": dep,
                              "formula": " + ".join(f"Q({s})" for s in route), "index": len(residuals),
                              "bit": 1 << (len(residuals) - first), "terms": mine,
                              "unit": unit or "residual units", "id": f"RES_{c_identifier(sec.name).upper()}",
                              "depends_ids": [raw[j]["id"] for j in range(n_raw) if dep >> j & 1],
                              "adaptive": _adaptive_note(lim.adaptive, chain),
                              "fast": lim.fast.as_dict() if lim.fast is not None else None,
                              "bit_id": f"BIT_{c_identifier(sec.name).upper()}",
                              "noise": ({"arg": c_float(2.0 ** -lim.noise.shift), "shift": lim.noise.shift,
                                         "weight_text": f"2^-{lim.noise.shift}"}
                                        if lim.noise is not None else None),
                              "trim": (dict(lim.trim.as_dict(), shift=lim.trim.shift)
                                       if lim.trim is not None else None)})
        bank_res.append(len(residuals))
        banks.append({
            "name": c_identifier(b.name), "NAME": c_identifier(b.name).upper(), "size": len(b.sections),
            "id": f"BANK_{c_identifier(b.name).upper()}",
            "index": len(banks), "first": first, "residuals": residuals[first:],
            "patterns": _pattern_status(b.logic, max_patterns),
            "table_rows": [f"{f}: must {{{_fired(b.logic, m)}}}, may {{{_fired(b.logic, y)}}}"
                           for f, m, y in zip(b.logic.faults, b.logic.must, b.logic.may)],
            "n_faults": len(b.logic.faults),
            "fault_strings": [f'"{f}"' for f in b.logic.faults] + ['""'] * (max_faults - len(b.logic.faults)),
            "faults": [{"NAME": c_identifier(f).upper(), "label": f, "modelled": m}
                       for f, m in zip(b.logic.faults, b.logic.modelled)]})
    _mark_history(raw, derived, residuals)
    axes = []
    for ax in design.axes:
        a_terms, a_res, thr, per, adapt, nlev, nnote, trim = [], [], [], [], [], [], [], []
        for b in ax.banks:
            for sec, lim, unit in zip(b.sections, b.limits, b.units or ("",) * len(b.sections)):
                b32, a32 = sec.float32()
                notes, den_note = residual_notes(sec)
                for k, sig in enumerate(ax.chain.routes[sec.name]):
                    a_terms.append({"coef": [c_float(v) for v in b32[k]], "residual": sec.name, "signal": sig,
                                    "note": notes[k]})
                a_res.append({"name": sec.name, "a": [c_float(v) for v in a32], "note": den_note})
                thr.append(c_float(lim.threshold))
                per.append(f"{lim.persistence}u")
                adapt.append([c_float(v) for v in _adapt_row(lim.adaptive, design.sample_time)])
                nlev.append(c_float(noise_level(lim.noise.level)) if lim.noise is not None else c_float(0.0))
                nnote.append(noise_note(lim.noise, unit))
                trim.append(c_float(lim.trim.limit if lim.trim is not None else 0.0))
        der = []
        for d, note in zip(ax.chain.derived, derived_notes(ax.chain, getattr(ax, "maps", None))):
            if d.role == "map":
                coefs = list(d.section.coefficients32()) + [0.0] * (5 - len(d.section.terms))
            else:
                b32, a32 = d.section.float32()
                coefs = list(b32[0]) + list(a32)
            der.append({"name": f"{d.name} = {d.role}({d.source})", "coef": [c_float(v) for v in coefs],
                        "note": note})
        name = c_identifier(ax.name)
        axes.append({"name": name, "NAME": name.upper(), "label": ax.name,
                     "filters": [check_comment(f"{label}(s) = {text}") for label, text in derived_filters(ax.chain)],
                     "parameters": parameter_lines(
                         [s.symbolic for b in ax.banks for s in b.sections]
                         + [getattr(d.section, "symbolic", None) for d in ax.chain.derived]),
                     "range_lo": [c_float(lo) for lo, _ in ax.input_range],
                     "range_hi": [c_float(hi) for _, hi in ax.input_range],
                     "derived": der, "terms": a_terms, "residuals": a_res, "thresholds": thr,
                     "persistence": per, "adapt": adapt, "noise_level": nlev, "noise_note": nnote,
                     "trim_limit": trim,
                     "trim_limit_note": [r["unit"] for r in residuals],
                     "step_indent": " " * len(f"void {prefix}_{name}_step(")})
    partners = _partners(design, derived, sig_id)
    gain_ids, gain_values = _partner_gain_table(design, partners)
    for a, values in zip(axes, gain_values):
        a["partner_gain"] = values
    rate = design.sample_rate_hz
    filters = []        # the derived signals' filters, once for the axes that share them
    for a in axes:
        if filters and filters[-1]["lines"] == a["filters"]:
            filters[-1]["axes"].append(a["label"])
        elif a["filters"]:
            filters.append({"axes": [a["label"]], "lines": a["filters"]})
    return {
        "prefix": prefix, "PREFIX": PREFIX, "name": design.name, "config_file": config_file, "tool": tool,
        "schema": design.schema_version, "digest": design.digest,
        "sample_time": c_float(design.sample_time), "sample_rate": c_float(rate),
        "sample_time_text": "%.9g" % design.sample_time, "rate_text": "%.9g" % rate,
        "period_us": int(round(design.sample_time * 1e6)),
        "period_text": "%.6g ms" % (design.sample_time * 1e3),
        "inhibit": design.settings.inhibit_samples,
        "tustin_k": None if design.tustin_k is None else repr(float(design.tustin_k)),
        "tustin_text": tustin_text(design.sample_time, design.settings.prewarp_hz),
        "isolation_hold": design.settings.isolation_hold,
        "quiet": design.settings.quiet_fraction > 0, "quiet_fraction": c_float(design.settings.quiet_fraction),
        "quiet_q31": quiet_q31(design.settings.quiet_fraction),
        "quiet_text": "%.9g" % design.settings.quiet_fraction,
        "adaptive": any(r["adaptive"] for r in residuals),
        "adaptive_rate": any(r["adaptive"] and r["adaptive"]["rate"] for r in residuals),
        "adaptive_share": any(r["adaptive"] and r["adaptive"]["share"] for r in residuals),
        "fast": any(r["fast"] for r in residuals),
        "noise": any(r["noise"] for r in residuals), "noise_clip": NOISE_CLIP, "noise_field": "noise_weight",
        "trim": any(r["trim"] for r in residuals),
        "axes": axes, "filters": filters, "raw_inputs": raw, "signals": signals, "derived": derived, "terms": terms,
        "maps": [d for d in derived if d["map"]], "partners": partners, "partner_gains": gain_ids,
        "residuals": residuals, "banks": banks, "bank_res": bank_res,
        "max_faults": max_faults, "max_patterns": max_patterns, "flags": FLAGS,
        "step_indent": " " * len(f"void {prefix}_step("),
        "sample_t": "float",
        "inline_kernels": True,
        "step_with_indent": " " * len(f"void {prefix}_step_with("),
        "batch_indent": " " * len(f"void {prefix}_batch("),
        "batch_step_indent": " " * len(f"        {prefix}_step("),
    }


def design_json(design):
    """``design.json``: the canonical description the digest hashes
    (:func:`codegen.discrete.design.canonical_json`), so two generations diff by number."""
    if not design.description:
        raise ValueError(f"design {design.name}: no canonical description to write as design.json")
    return design.description


def render(design, config_file="configs/fly_safe.toml", units=None, report=None, app_files=None,
           tool="generate-firmware"):
    """``{file name: text}`` of the generated project. ``report``: extra
    template variables for ``report.md`` (build and verification figures);
    ``app_files(ctx, env, files)``: an application's own files (the Fly Safe
    sketch), given the FDI files rendered so far."""
    ctx = context(design, config_file, units, tool)
    env = environment()
    p = ctx["prefix"]
    update_files = render_update(design, ctx)
    ctx["update_source"] = f"{p}_update.c" if f"{p}_update.c" in update_files else None
    files = {
        f"{p}.h": env.get_template("fdi.h.j2").render(ctx),
        f"{p}.c": env.get_template("fdi.c.j2").render(ctx),
        f"{p}_replay.c": env.get_template("replay.c.j2").render(ctx),
        "Makefile": env.get_template("Makefile.j2").render(ctx),
    }
    files.update(update_files)
    if app_files is not None:
        files.update(app_files(ctx, env, dict(files)))
    files["design.json"] = design_json(design)
    if report is not None:
        files["report.md"] = env.get_template("report.md.j2").render(dict(ctx, **report))
    return files
