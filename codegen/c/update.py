"""The on-target parameter update, rendered: ``fdi_<name>_update.{h,c}`` run
the coefficient program of :mod:`codegen.discrete.coefficients` (the one
owner of the shipped numbers) as straight-line C doubles, and the parameter
record that carries new values over the frames."""
from __future__ import annotations

import math
import struct
import zlib

from codegen.c.common import environment
from codegen.config import AXIS_PARAMETERS
from codegen.config.fdi import UPDATE_CHECK_DEFAULTS
from codegen.discrete.coefficients import FLT_MAX, POLE_RADIUS
from codegen.discrete.input_maps import MAP_TERM, partner_gain_slots
from codegen.discrete.provenance import map_expressions_text, residual_notes

# --- the parameter record (frames) ---------------------------------------------

RECORD_VERSION = 2
RESULTS = ("applied", "crc", "version", "incomplete", "nonfinite", "unstable", "index", "rollback", "implausible",
           "cleared", "busy", "withheld", "rolled_back")
#: phases of the check after an update (register REG_CHECK + axis, bits 0-3)
CHECK_PHASES = ("idle", "reference", "probation")
#: outcomes of the last check of an axis (bits 4-7)
CHECK_OUTCOMES = ("none", "passed", "withheld", "alarm", "level")
#: register of an axis's check state: + axis
REG_CHECK = 0x4800
#: words of a parameter record: head, revision, each parameter as two words, CRC
RECORD_WORDS = 3 + 2 * len(AXIS_PARAMETERS)
#: revisions a record may carry: above 0 (every axis starts at 0), at most 2^32 - 1
REVISION_MAX = 0xFFFFFFFF
#: register index of the revision clear (write: the axis; docs/update.md)
REG_CLEAR_REVISION = 0x0040
#: parameters that are positive by physics (inductance, resistance, gains,
#: torque constant, inertias, lever arms, efficiency, stiffness): a record must
#: keep them > 0 whatever its relative range; the damping and friction terms may be 0
POSITIVE = ("L_m", "R_m", "K_p", "K_i", "k_t", "J_a", "L_g", "eta", "k_s", "L_a", "J_e")
#: at most 1 by physics
AT_MOST_ONE = ("eta",)
DEFAULT_RELATIVE = 0.5


def check_revision(revision):
    """``revision`` when it is an integer 1..2^32-1, else ValueError (it would
    not travel as the record's u32: -1 or 2^32 + 7 used to wrap to 0xFFFFFFFF,
    after which every later record of the axis is a rollback)."""
    if isinstance(revision, bool) or not isinstance(revision, int):
        raise ValueError(f"revision {revision!r}: not an integer")
    if not 1 <= revision <= REVISION_MAX:
        raise ValueError(f"revision {revision}: must be 1..{REVISION_MAX} (the device applies a record only above "
                         "the last revision it applied to the axis, 0 at first; see docs/update.md for the clear "
                         "register that takes an axis back to 0)")
    return revision


def record_words(axis, values, names=tuple(AXIS_PARAMETERS), version=RECORD_VERSION, revision=1):
    """32-bit words of a parameter record: ``[version | axis | n | 0]``, the
    revision u32 (monotonic: the node refuses one not above the last it applied
    to that axis; 1..2^32-1, checked), each parameter as float64 (low word
    first), then CRC-32 (zlib) of the bytes before."""
    check_revision(revision)
    for what, v in (("axis", axis), ("version", version)):
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 0xFF:
            raise ValueError(f"{what} {v!r}: must be an integer 0..255 (one byte of the record's head)")
    body = struct.pack("<BBBBI", version, axis, len(names), 0, revision)
    body += b"".join(struct.pack("<d", float(values[n])) for n in names)
    words = list(struct.unpack(f"<{len(body) // 4}I", body))
    return words + [zlib.crc32(body) & 0xFFFFFFFF]


def parameter_limits(parameters, relative=None):
    """[(name, lo, hi)] a record's parameter must lie in: identified value d
    times (1 + a) .. (1 + b), (a, b) from ``relative`` {name: (a, b) or r (=
    (-r, r))}, default +-0.5 (|d| for a negative d); lo > 0 for
    :data:`POSITIVE` (the smallest positive double), hi <= 1 for eta."""
    out = []
    for name, d in parameters:
        r = (relative or {}).get(name, DEFAULT_RELATIVE)
        a, b = (-r, r) if isinstance(r, (int, float)) else r
        lo, hi = d + a * abs(d), d + b * abs(d)
        if name in POSITIVE:
            lo = max(lo, math.ulp(0.0))
        if name in AT_MOST_ONE:
            hi = min(hi, 1.0)
        out.append((name, float(lo), float(hi)))
    return out


def check_windows(design):
    """(reference, probation) samples and, per axis, the counter level of each
    residual (``floor(level x persistence)``): the post-update check of
    ``[fdi.update_check]`` (docs/update.md), as the node runs it."""
    chk = getattr(design.settings, "update_check", UPDATE_CHECK_DEFAULTS)
    rate = 1.0 / design.sample_time
    levels = [[int(math.floor(chk["level"] * lim.persistence)) for b in ax.banks for lim in b.limits]
              for ax in design.axes]
    return int(round(chk["reference_s"] * rate)), int(round(chk["probation_s"] * rate)), levels


def plausible(limits, values):
    """Names of the finite ``values`` outside their ``limits`` (as the C commit)."""
    return [n for n, lo, hi in limits if math.isfinite(values[n]) and not lo <= values[n] <= hi]


# --- C emission ---------------------------------------------------------------------

#: C names of the Tustin constants the update program multiplies by (the others keep their literal)
TUSTIN_MACROS = {"K": "TUSTIN_K", "K^2": "TUSTIN_K2"}


def _c_operand(v):
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"non-finite constant {v!r} in the update program")
        if getattr(v, "symbol", None) in TUSTIN_MACROS:
            return TUSTIN_MACROS[v.symbol]
        return f"({v.hex()})" if v < 0 or (v == 0 and math.copysign(1.0, v) < 0) else v.hex()
    return v if v.startswith("t") and v[1:].isdigit() else f"p->{v}"


def _decimals(values):
    """``"; 2000.0, 0.5"``: the decimal (shortest round-trip) form of every
    float among ``values`` written as a literal, for the comment beside their
    hex literals (a constant folded from K also by its symbol: ``-8000000.0 =
    -2 K^2``); "" if none."""
    floats = [float.__repr__(v) + (f" = {v.symbol}" if getattr(v, "symbol", None) else "")
              for v in values if isinstance(v, float) and getattr(v, "symbol", None) not in TUSTIN_MACROS]
    return f"; {', '.join(floats)}" if floats else ""


def _c_lines(program, res_ids, term_ids, notes, extra_targets, extra_sources=None):
    """The program's C lines: ``ops`` (one double operation each), ``outs``
    (the b and a tables; ``res_ids``, ``term_ids``: the header's index macro of
    each residual and term; ``notes``: per residual its terms' and its
    denominator's provenance comments) and ``extras`` (the input-map values,
    into ``x[]``; ``extra_targets``: the table element each is stored in,
    ``(C lvalue, note)``; ``extra_sources``: {extra name: " = its expression"})."""
    ops = []
    for dest, op, a, b in program.ops:
        rhs = f"-{_c_operand(a)}" if op == "neg" else f"{_c_operand(a)} {op} {_c_operand(b)}"
        note = _decimals((a,) if op == "neg" else (a, b))
        ops.append(f"const double {dest} = {rhs};" + (f"  /* {note[2:]} */" if note else ""))
    outs, t = [], 0
    for i, (name, ins, bs, a, _) in enumerate(program.sections):
        term_notes, den_note = notes[i]
        for sig, row, note in zip(ins, bs, term_notes):
            outs.append(" ".join(f"b[{term_ids[t]}][{m}] = {_c_operand(v)};" for m, v in enumerate(row))
                        + f"  /* {note}{_decimals(row)} */")
            t += 1
        outs.append(" ".join(f"a[{res_ids[i]}][{m}] = {_c_operand(v)};" for m, v in enumerate(a))
                    + f"  /* {den_note}{_decimals(a)} */")
    sources = extra_sources or {}
    extras = [{"value": f"x[{k}] = {_c_operand(v)};  /* {name}{sources.get(name, '')}{_decimals((v,))} */",
               "store": f"{target} = (float)x[{k}];  /* {note} */"}
              for k, ((name, v), (target, note)) in enumerate(zip(program.extras, extra_targets))]
    return ops, outs, extras


def _extra_targets(design, ctx):
    """``[(C lvalue, note)]`` of the program's extras in the axis table: an
    input map's term ``map:<reading>:<j>`` is ``derived[<its map>][j]``, a
    partner gain ``partner:<reading>:<k>`` its ``partner_gain[]`` slot."""
    chain = design.axes[0].chain
    gain_ids = {(p["source"], k): r["table_id"] for p in ctx["partners"]
                for k, r in enumerate(p["axes"][0]["readings"]) if r["table_id"]}
    out = []
    for name, _ in design.axes[0].update.extras:
        kind, reading, k = name.split(":")
        if kind == MAP_TERM:
            d = next(i for i, x in enumerate(chain.derived) if x.role == "map" and x.source == reading)
            c, p, q = chain.derived[d].section.terms[int(k)]
            out.append((f"c->derived[{ctx['PREFIX']}_{ctx['derived'][d]['id']}][{k}]",
                        f"{chain.derived[d].name}: coefficient of x^{p} o^{q}"))
        else:
            m = next(x for x in chain.derived if x.role == "map" and x.source == reading)
            r = m.section.partner[int(k)][0]
            gid = gain_ids.get((reading, int(k)))
            if gid is None:
                raise ValueError(f"{name}: no partner_gain slot in the table")
            out.append((f"c->partner_gain[{ctx['PREFIX']}_{gid}]", f"gain of {r} in the other axis's {m.name}"))
    return out


def tustin_macros(program, derivation):
    """``[{name, hex, dec, what}]`` of the Tustin constants the program's
    operations name (:data:`TUSTIN_MACROS`); ``derivation``: how K follows
    from the sample time (:func:`codegen.discrete.provenance.tustin_text`)."""
    used = {v.symbol for _, _, a, b in program.ops for v in (a, b) if getattr(v, "symbol", None) in TUSTIN_MACROS}
    used |= {v.symbol for s in program.sections for row in (*s[2], s[3]) for v in row
             if getattr(v, "symbol", None) in TUSTIN_MACROS}
    K = program.K
    rows = [("K", K, f"1/s, {derivation}:"), ("K^2", K * K, "K * K =")]
    return [{"name": TUSTIN_MACROS[sym], "hex": float(value).hex(), "dec": repr(float(value)), "what": what}
            for sym, value, what in rows if sym in used]


def _c_value(name, value):
    """One parameter value of a table: its hex literal and, for the comment, its
    decimal form and unit."""
    return {"name": name, "hex": _c_operand(float(value)), "dec": repr(float(value)),
            "unit": AXIS_PARAMETERS.get(name, "")}


def table_layout(design):
    """Float-word offsets in an axis table: (term_b, res_a, words before persistence)."""
    ax = design.axes[0]
    n_raw, n_der = len(ax.chain.raw_inputs), len(ax.chain.derived)
    n_terms = sum(len(ax.chain.routes[s.name]) for b in ax.banks for s in b.sections)
    n_res = sum(len(b.sections) for b in ax.banks)
    term_b = 2 * n_raw + 5 * n_der + len(partner_gain_slots(design))
    res_a = term_b + 3 * n_terms
    return term_b, res_a, res_a + 3 * n_res


def render(design, ctx):
    """``{fdi_<name>_update.h, .c}`` for a design whose axes carry an update
    program (Tustin) over at least one parameter, else ``{}``; ``ctx``: the emitter's template variables."""
    programs = [getattr(ax, "update", None) for ax in design.axes]
    if any(p is None for p in programs):
        return {}
    if any(p != programs[0] for p in programs[1:]):
        raise ValueError("the axes' update programs differ; the generated update needs one per design")
    prog = programs[0]
    if not prog.inputs:     # coefficients that depend on no parameter: nothing to update
        return {}
    for ax in design.axes:
        names = [s.name for b in ax.banks for s in b.sections]
        if names != [s[0] for s in prog.sections]:
            raise ValueError(f"axis {ax.name}: residuals {names} differ from the update program's")
    P = ctx["PREFIX"]
    sections = [s for b in design.axes[0].banks for s in b.sections]
    notes = []
    for sec in sections:
        terms, den = residual_notes(sec)
        notes.append(([f"{sec.name}: {x}: {n}" for x, n in zip(sec.inputs, terms)], f"{sec.name}: {den}"))
    ops, outs, extras = _c_lines(prog, [f"{P}_{r['id']}" for r in ctx["residuals"]],
                                 [f"{P}_{t['id']}" for t in ctx["terms"]], notes, _extra_targets(design, ctx),
                                 map_expressions_text(getattr(design.axes[0], "maps", None)))
    width = max(len(n) for n in prog.inputs)
    term_b, res_a, words = table_layout(design)
    ctx = dict(ctx, params=[{"name": n, "unit": AXIS_PARAMETERS.get(n, ""), "pad": " " * (width + 1 - len(n))}
                            for n in prog.inputs],
               results=RESULTS, record_version=RECORD_VERSION, record_words=3 + 2 * len(prog.inputs),
               reg_clear_revision=f"0x{REG_CLEAR_REVISION:04X}u", reg_check=f"0x{REG_CHECK:04X}u",
               check_phases=CHECK_PHASES, check_outcomes=CHECK_OUTCOMES,
               check=dict(zip(("reference", "probation", "levels"), check_windows(design)),
                          level=getattr(design.settings, "update_check", UPDATE_CHECK_DEFAULTS)["level"]),
               limits=[{"name": ax.name, "NAME": c_ax["NAME"],
                        "lo": [_c_value(n, lo) for n, lo, _ in lim], "hi": [_c_value(n, hi) for n, _, hi in lim]}
                       for ax, c_ax in zip(design.axes, ctx["axes"])
                       for lim in [parameter_limits([(n, dict(ax.parameters)[n]) for n in prog.inputs],
                                                    getattr(design.settings, "update_limits", None))]],
               table_words=words, word_term_b=term_b, word_res_a=res_a, ops=ops, outputs=outs, extras=extras,
               n_terms=prog.n_terms, n_res=len(prog.sections),
               constants=[f"{n} = {v!r}" for n, v in prog.constants],
               K_text=repr(prog.K), tustin_macros=tustin_macros(prog, ctx["tustin_text"]), radius_text=repr(POLE_RADIUS),
               radius=POLE_RADIUS.hex(), radius2=(POLE_RADIUS * POLE_RADIUS).hex(),
               radius_dec=repr(POLE_RADIUS), radius2_dec=repr(POLE_RADIUS * POLE_RADIUS),
               defaults=[{"name": ax.name, "NAME": c_ax["NAME"],
                          "vals": [_c_value(n, float(dict(ax.parameters)[n])) for n in prog.inputs]}
                         for ax, c_ax in zip(design.axes, ctx["axes"])],
               flt_max=FLT_MAX.hex(), dbl_max=(1.7976931348623157e308).hex(),
               flt_max_dec=repr(FLT_MAX), dbl_max_dec=repr(1.7976931348623157e308))
    env = environment()
    p = ctx["prefix"]
    return {f"{p}_update.h": env.get_template("update/fdi_update.h.j2").render(ctx),
            f"{p}_update.c": env.get_template("update/fdi_update.c.j2").render(ctx)}
