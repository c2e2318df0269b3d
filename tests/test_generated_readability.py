"""Generated C a reviewer reads easily (issue 13, part 6): the header's index
macros instead of literal indices, units beside residuals and thresholds, the
decimal value beside every hex float (float32 update) and the real value
beside every q31 integer, and ``design.json`` next to the C: the canonical
description whose SHA-256 is the digest in the header."""
import difflib
import hashlib
import importlib
import json
import math
import re
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from codegen.apps.fly_safe import fly_safe_banks, fly_safe_design
from codegen.c.float32 import render, signal_units
from codegen.c.output import MARKER
from codegen.c.q31 import render_fixed
from codegen.config import load_config
from codegen.discrete.qformats import design_fixed

ROOT = Path(__file__).resolve().parent.parent
F32 = ROOT / "generated" / "fly_safe"
Q31 = ROOT / "generated" / "fly_safe_q31"
OUTPUTS = [(F32, "fdi_fly_safe"), (Q31, "fdi_fly_safe_q31")]


@lru_cache(maxsize=None)
def default():
    cfg = load_config()
    banks = fly_safe_banks(cfg)
    return cfg, banks, fly_safe_design(cfg)


# --- design.json -------------------------------------------------------------------

def header_digest(text):
    found = re.findall(r'#define \w+_DIGEST "([0-9a-f]{64})"', text)
    assert len(found) == 1
    return found[0]


@pytest.mark.parametrize("out, prefix", OUTPUTS)
def test_committed_design_json_hashes_to_the_header_digest(out, prefix):
    data = (out / "design.json").read_bytes()
    assert hashlib.sha256(data).hexdigest() == header_digest((out / f"{prefix}.h").read_text())
    assert "design.json" in (out / MARKER).read_text().splitlines()  # the output marker owns it
    # canonical: re-serialising the parsed text gives the same bytes (sorted keys, stable floats)
    again = json.dumps(json.loads(data), sort_keys=True, indent=1) + "\n"
    assert again.encode() == data


def test_rendered_design_json_is_the_digested_description():
    cfg, banks, design = default()
    files = render(design, units=signal_units(banks))
    fixed = render_fixed(design_fixed(design, cfg), units=signal_units(banks))
    assert files["design.json"] == fixed["design.json"] == design.description
    assert hashlib.sha256(files["design.json"].encode()).hexdigest() == design.digest
    assert design.digest in files["fdi_fly_safe.h"] and design.digest in fixed["fdi_fly_safe_q31.h"]


def test_a_changed_threshold_shows_as_one_changed_number_in_design_json():
    """Two versions diff by number: doubling one threshold changes one line."""
    cfg, banks, design = default()
    settings = cfg.fdi
    lim = settings.residuals["r3_MA"]
    residuals = dict(settings.residuals, r3_MA=type(lim)(**{**lim.__dict__, "threshold": 2 * lim.threshold}))
    changed = fly_safe_design(cfg, settings=type(settings)(**{**settings.__dict__, "residuals": residuals}))
    diff = [ln for ln in difflib.unified_diff(design.description.splitlines(), changed.description.splitlines(),
                                              lineterm="", n=0) if ln[:1] in "+-" and ln[:3] not in ("---", "+++")]
    assert diff == [f"-    {lim.threshold!r},", f"+    {2 * lim.threshold!r},"]
    assert changed.digest == hashlib.sha256(changed.description.encode()).hexdigest() != design.digest


# --- index macros ------------------------------------------------------------------

#: arrays of the generated kernels and the header macro family that indexes them
FAMILY = {
    "sig": "SIG", "sig_z1": "SIG", "sig_z2": "SIG",
    "res_z1": "RES", "res_z2": "RES", "res_y1": "RES", "res_y2": "RES", "res_a": "RES", "res_post": "RES",
    "threshold": "RES", "persistence": "RES", "count": "RES", "DEPENDS": "RES",
    "raw": "IN", "inhibit": "IN", "range_lo": "IN", "range_hi": "IN", "IN_SHIFT": "IN",
    "fired": "BANK", "settle": "BANK", "status": "BANK", "N_FAULTS": "BANK", "PATTERN_STATUS": "BANK",
    "FAULT_NAMES": "BANK", "BANK_RES": "BANK",
    "derived": "DER", "derived_b": "DER", "derived_a": "DER", "derived_post": "DER", "der_y1": "DER", "der_y2": "DER",
    "term_b": "TERM", "partner": "PARTNER_SLOT", "partner_gain": "PARTNER", "LIMITS": "RES", "axis": "AXIS",
}
#: calls whose first index argument (position) names a reading, signal, residual or bank
CALLS = {"take_reading": (0, "IN"), "inhibit_tick": (0, "IN"), "shift": (0, "SIG"),
         "evaluate": (2, "RES"), "status_word": (1, "BANK"), "bank_init": (1, "BANK")}


def code_of(text):
    """C text without comments and string literals."""
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    return re.sub(r'"(?:\\.|[^"\\])*"', '""', text)


def index_problems(c_text, header_text):
    """Every literal index (or a macro of the wrong family) into an array, call
    or designated initialiser that a header macro could name: ``[(what, index)]``."""
    prefix = re.search(r"#define (\w+)_SCHEMA_VERSION", header_text).group(1)
    macros = set(re.findall(rf"#define ({prefix}_\w+)", header_text))
    code = code_of(c_text)
    problems = []

    def check(what, index, family):
        index = index.strip()
        if re.fullmatch(r"\d+u?", index):
            problems.append((what, index))
        elif index.startswith(f"{prefix}_N_"):
            pass                       # an array size or a bound (declarations, BANK_RES[N_BANKS])
        elif index.startswith(prefix) and not (index in macros and index.startswith(f"{prefix}_{family}_")):
            problems.append((what, index))

    for name, index in re.findall(r"(?:->|\b)(\w+)\[([^\[\]]+)\]", code):
        if name in FAMILY:
            check(name, index, FAMILY[name])
    for name, (pos, family) in CALLS.items():
        for args in re.findall(rf"\b{name}\(([^()]*)\)", code):
            parts = args.split(",")
            if len(parts) > pos and not parts[pos].strip().startswith(("uint32_t", "const", "float", "int")):
                check(name, parts[pos], family)
    for case in re.findall(r"\bcase\s+([^:]+):", code):
        check("case", case, "BANK")
    # designated initialisers of the tables: [MACRO] = ...
    for table, body in re.findall(r"\b(\w+)\[[^\]]*\](?:\[[^\]]*\])?\s*=\s*\{(.*?)\n\};", code, flags=re.S):
        if table in FAMILY:
            for index in re.findall(r"^\s*\[([^\]]+)\]\s*=", body, flags=re.M):
                check(table, index, FAMILY[table])
    return problems


def test_the_checker_finds_literal_indices():
    header = "#define FDI_X_SCHEMA_VERSION 1u\n#define FDI_X_SIG_A 7u\n#define FDI_X_RES_R 0u\n"
    assert index_problems("y = st->sig[7]; shift(7u, st); z = st->res_z1[FDI_X_SIG_A];", header) == [
        ("sig", "7"), ("res_z1", "FDI_X_SIG_A"), ("shift", "7u")]
    assert index_problems("y = st->sig[FDI_X_SIG_A]; st->count[i] = 0u; /* sig[3] */", header) == []
    assert index_problems("y = c->term_b[4][0]; z = c->derived[FDI_X_SIG_A][1];", header) == [
        ("term_b", "4"), ("derived", "FDI_X_SIG_A")]


@pytest.mark.parametrize("out, prefix", OUTPUTS)
def test_no_literal_index_where_the_header_has_a_macro(out, prefix):
    c_text = (out / f"{prefix}.c").read_text()
    assert index_problems(c_text, (out / f"{prefix}.h").read_text()) == []
    # the kernels do index through the macros (the check above is not vacuous)
    assert len(re.findall(rf"st->sig(?:_z[12])?\[{prefix.upper()}_SIG_\w+\]", c_text)) > 40
    assert re.search(rf"\[{prefix.upper()}_RES_R1_PS\] = \S+,  /\* [-0-9.e]* ?A \*/", c_text)


def test_the_update_writes_its_tables_through_the_macros():
    code = code_of((F32 / "fdi_fly_safe_update.c").read_text())
    rows = re.findall(r"\ba\[(\w+)\]\[[01]\] =", code)
    assert len(rows) == 2 * 5 and all(r.startswith("FDI_FLY_SAFE_RES_") for r in rows)
    terms = re.findall(r"\bb\[(\w+)\]\[[012]\] =", code)
    assert len(terms) == 3 * 10 and all(t.startswith("FDI_FLY_SAFE_TERM_") for t in terms)


# --- units and real values ---------------------------------------------------------

def threshold_comments(c_text):
    """``{residual macro: [(value, unit), ...]}`` of the ``.threshold`` tables (per axis)."""
    out = {}
    for body in re.findall(r"\.threshold = \{(.*?)\}", c_text, flags=re.S):
        for name, value, note in re.findall(r"\[(\w+)\] = (-?[\d.e+-]+)f?,?\s*/\* ([^*]*) \*/", body):
            out.setdefault(name.rsplit("_RES_", 1)[1], []).append((value, note.split()))
    return out


EXPECTED_UNITS = {"R1_PS": "A", "R2_PS": "A", "R2_MA": "rad", "R3_MA": "m", "R1P_MA": "rad"}


def test_residual_units_are_those_of_the_fault_each_is_normalised_to():
    _, banks, design = default()
    units = {f.name: f.unit for f in banks["pitch"]["power_stage"]} | \
        {f.name: f.unit for f in banks["pitch"]["mechanical"]}
    assert {k.upper(): v for k, v in units.items()} == EXPECTED_UNITS
    assert design.axes[0].banks[1].units == ("rad", "m", "rad")
    header = (F32 / "fdi_fly_safe.h").read_text()
    assert "#define FDI_FLY_SAFE_RES_R3_MA 3u  /* m, bank mechanical" in header


def test_a_residual_not_normalised_to_a_fault_claims_no_unit():
    import dataclasses
    _, banks, _ = default()
    f = banks["pitch"]["mechanical"][1]                      # r3_MA: y_a fault, DC gain 1 (m)
    doubled = dataclasses.replace(f, fault_numerators=tuple(tuple(2 * c for c in n) for n in f.fault_numerators))
    assert f.unit == "m" and doubled.unit == ""


def test_float32_thresholds_carry_their_units():
    found = threshold_comments((F32 / "fdi_fly_safe.c").read_text())
    assert {k: {note[-1] for _, note in v} for k, v in found.items()} == {k: {u} for k, u in EXPECTED_UNITS.items()}


def test_q31_thresholds_and_mantissas_carry_their_real_values():
    cfg, _, design = default()
    found = threshold_comments((Q31 / "fdi_fly_safe_q31.c").read_text())
    assert set(found) == set(EXPECTED_UNITS)
    for name, rows in found.items():
        assert len(rows) == len(design.axes)
        for (code, (real, unit)), ax in zip(rows, design.axes):
            residual = next(s.name for b in ax.banks for s in b.sections if s.name.upper() == name)
            assert unit == EXPECTED_UNITS[name]
            assert float(real) == pytest.approx(design.threshold(ax.name, residual), rel=1e-4)
    # each residual term's comment is the SI coefficient the mantissas realise (design b)
    text = (Q31 / "fdi_fly_safe_q31.c").read_text()
    pitch = text.split("_AXIS_PITCH] = {", 1)[1].split("_AXIS_YAW] = {", 1)[0]
    body = pitch.split(".term_b = {", 1)[1].split("}\n            },", 1)[0] + "}"
    rows = re.findall(r"\[FDI_FLY_SAFE_Q31_TERM_(\w+)\] = \{ (-?\d+), (-?\d+), (-?\d+) \},?\s*/\* ([^;]*); = ", body)
    ax = design.axes[0]
    sections = {s.name: s for b in ax.banks for s in b.sections}
    terms = {f"{r}_{sig}".upper(): (r, k) for r in sections for k, sig in enumerate(ax.chain.routes[r])}
    assert len(rows) == len(terms)
    for term, *_, reals in rows:
        residual, k = terms[term]
        for real, exact in zip(reals.split(", "), sections[residual].b[k]):
            assert float(real) == pytest.approx(exact, rel=1e-6, abs=1e-12)


def test_every_hex_float_of_the_update_has_its_decimal_beside_it():
    lines = (F32 / "fdi_fly_safe_update.c").read_text().splitlines()
    hexes = re.compile(r"-?0x[0-9a-f]+(?:\.[0-9a-f]*)?p[-+]\d+")
    checked = 0
    for n, line in enumerate(lines, 1):
        code, _, comment = line.partition("/*")
        values = [float.fromhex(h) for h in hexes.findall(code)]
        if not values:
            continue
        decimals = [float(d) for d in re.findall(r"(?<![\w.])-?\d+(?:\.\d*)?(?:e[-+]?\d+)?", comment)]
        assert all(any(v == d for d in decimals) for v in values), f"line {n}: {line}"
        checked += len(values)
    assert checked > 100


@pytest.mark.parametrize("arith", ["float32", "q31"])
def test_a_users_model_gets_the_same_readable_c_and_design_json(tmp_path, arith):
    """tvcfdi generate (another model, one bank, no Fly Safe names): macros
    only, units from the model's faults, design.json hashing to the digest."""
    from tvcfdi.model_firmware import generate_model
    out = tmp_path / "out"
    generate_model(ROOT / "examples" / "models" / "mechanical.toml", [[0, 1, 0], [0, 0, 1]], out, arith=arith,
                   log=lambda m: None)
    prefix = "fdi_mechanical_pitch" + ("_q31" if arith == "q31" else "")
    header = (out / f"{prefix}.h").read_text()
    c_text = (out / f"{prefix}.c").read_text()
    assert index_problems(c_text, header) == []
    assert hashlib.sha256((out / "design.json").read_bytes()).hexdigest() == header_digest(header)
    assert "design.json" in (out / MARKER).read_text().splitlines()
    units = [note[-1] for rows in threshold_comments(c_text).values() for _, note in rows]
    assert units == ["rad", "m"]  # r_f2_MA: beta fault (rad), r_f3_MA: y_a fault (m)


#: a dotted project name cited in a comment: a module, then attributes
CITED = re.compile(r"\b(?:codegen|sim_harness)(?:\.[A-Za-z_][A-Za-z0-9_]*)+")


def _resolves(dotted):
    """True if ``dotted`` is a project module, or attributes of one."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        for attr in parts[cut:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return cut >= 2 or len(parts) == 1
    return False


def test_the_checker_refuses_a_module_of_the_old_flat_layout():
    assert _resolves("codegen.discrete.evaluation.DecisionLogic.table")
    assert not _resolves("codegen.evaluation.DecisionLogic.table")
    assert not _resolves("sim_harness.reference")


@pytest.mark.parametrize("root", ["templates", "generated"])
def test_every_python_name_the_c_cites_exists(root):
    """A reviewer follows a comment's module name to the Python that mirrors the C."""
    base = Path(__file__).resolve().parent.parent / root
    cited = {m.group(0).rstrip(".") for p in sorted(base.rglob("*")) if p.is_file()
             for m in CITED.finditer(p.read_text(errors="replace"))}
    assert cited, f"no module cited under {root}/"
    assert [c for c in sorted(cited) if not _resolves(c)] == []


# --- provenance: every coefficient row says where it comes from, and it does --------

ROW = re.compile(r"^\s*\[(\w+)\] = \{ ([^}]*) \},?\s*/\* (.*) \*/$", re.M)
PARAMETER_BLOCK = re.compile(r"Parameter values at generation \(SI\), per axis:\n(.*?)\n \*/", re.S)


def parameter_values(c_text):
    """``{axis: {name: value}}`` of the coefficient block's parameter list."""
    out, axis = {}, None
    for line in PARAMETER_BLOCK.search(c_text).group(1).splitlines():
        head = re.match(r" \*   (\w+): ", line)
        if head:
            axis = head.group(1)
        out.setdefault(axis, {}).update({n: float(v) for n, v in re.findall(r"(\w+) = (-?[\d.]+(?:e[-+]?\d+)?)", line)})
    return out


def derived_filters(c_text):
    """``{label: (num text, den text, {name: value})}`` of the block's derived-signal filters."""
    out = {}
    for label, num, den, rest in re.findall(r"^ \*   (\w+)\(s\) = \((.*?)\)/\((.*?)\)(?:, (.*))?$", c_text, re.M):
        values = {}
        for name, value in re.findall(r"(\w+) = ([^,]+)", rest or ""):
            hz = re.fullmatch(r"2 pi x (\S+) Hz", value)
            values[name] = 2 * math.pi * float(hz.group(1)) if hz else float(value.split()[0])
        out[label] = (num, den, values)
    return out


def tustin(num, den, K):
    """``(b, a)`` of ``num(s)/den(s)`` (descending coefficients) under ``s = K (1 - w)/(1 + w)``
    (CMSIS signs, ``a = -(A_1, A_2)/A_0``)."""
    n = len(den) - 1

    def image(p):
        out = np.zeros(n + 1)
        for i, c in enumerate(p):
            j = len(p) - 1 - i
            term = np.polynomial.polynomial.polymul(np.polynomial.polynomial.polypow([1, -1], j),
                                                    np.polynomial.polynomial.polypow([1, 1], n - j))
            out[:len(term)] += c * K ** j * term
        return out
    A = image(den)
    return image(num) / A[0], -A[1:] / A[0]


def coefficients(text, values, s=sp.Symbol("s")):
    """Descending coefficients in s of a polynomial's comment text at ``values``."""
    expr = sp.sympify(text.replace("^", "**"), locals={n: sp.Symbol(n) for n in values})
    return [float(c) for c in sp.Poly(expr.subs(values), s).all_coeffs()]


def check_provenance(c_text, header_text):
    """Every term_b, res_a and derived row of every axis carries its source
    (``= ...``), and that source, evaluated at the listed parameter values
    (the derived filters at theirs, Tustin with the header's K), gives the
    row's numbers (the real values of a q31 row). Returns the rows checked."""
    K = float(re.search(r"#define \w+_TUSTIN_K (\S+)", header_text).group(1))
    T = float(re.search(r"sample time (\S+) s", header_text).group(1))
    values = parameter_values(c_text)
    filters = derived_filters(c_text)
    checked = 0
    for axis, body in re.findall(r"\[\w+_AXIS_(\w+)\] = \{\n(.*?)\n        \}", c_text, flags=re.S):
        at = values[axis.lower()]
        rows = {}
        for table in ("term_b", "res_a", "derived", "derived_b", "derived_a"):
            part = re.search(rf"\.{table} = \{{\n(.*?)\n            \}}", body, flags=re.S)
            rows[table] = ROW.findall(part.group(1)) if part else []
        dens = {}
        for name, numbers, note in rows["res_a"]:
            source = note.split("; ", 1)[-1]
            assert source.startswith("= "), (axis, name, note)
            m = re.fullmatch(r"= (?:Tustin of D_(\w+) = (.*)|0: D_(\w+) = 1)", source)
            assert m, (axis, name, note)
            dens[name.rsplit("_RES_", 1)[1]] = coefficients(m.group(2), at) if m.group(1) else [1.0]
        for name, numbers, note in rows["term_b"]:
            got = [float(v.rstrip("f")) for v in (note.split("; ")[0] if ";" in note else numbers).split(", ")]
            source = note.split("; ", 1)[-1]
            m = re.fullmatch(r"= Tustin of N_\w+/D_(\w+), N_\w+ = (.*)", source)
            if m:
                b, _ = tustin(coefficients(m.group(2), at), dens[m.group(1).upper()], K)
            else:
                assert source.startswith("= ") and "Tustin" not in source, (axis, name, note)
                b = [coefficients(source[2:], at)[0], 0.0, 0.0]
            assert got == pytest.approx(list(b) + [0.0] * (3 - len(b)), rel=1e-6, abs=1e-12), (axis, name, note)
            checked += 1
        for name, numbers, note in rows["res_a"]:
            got = [float(v.rstrip("f")) for v in (note.split("; ")[0] if ";" in note else numbers).split(", ")]
            den = dens[name.rsplit("_RES_", 1)[1]]
            a = tustin([1.0], den, K)[1] if len(den) > 1 else []
            assert got == pytest.approx(list(a) + [0.0] * (2 - len(a)), rel=1e-6, abs=1e-12), (axis, name, note)
            checked += 1
        for name, numbers, note in rows["derived"] + rows["derived_b"]:
            m = re.search(r"= (Tustin(?: pre-warped at w_c)?) of (\w+)\(s\)$", note)
            if not m:           # an input map: x + c0 ..., each c_k by its expression in the parameters
                terms = re.search(r"map\(\w+\) = x \+ [^,]*((?:, c\d = [^,]+)+)$", note)
                assert terms, (axis, name, note)
                want = [float(sp.sympify(e).subs(at)) for e in re.findall(r", c\d = ([^,]+)", terms.group(1))]
                if rows["derived"]:
                    got = [float(v.rstrip("f")) for v in numbers.split(", ")][:len(want)]
                    assert got == pytest.approx(want, rel=1e-6), (axis, name, note)
                    checked += 1
                continue
            num, den, fvalues = filters[m.group(2)]
            fvalues = dict(at, **fvalues)
            k = K if m.group(1) == "Tustin" else fvalues["w_c"] / math.tan(fvalues["w_c"] * T / 2)
            b, a = tustin(coefficients(num, fvalues), coefficients(den, fvalues), k)
            if rows["derived"]:
                got = [float(v.rstrip("f")) for v in numbers.split(", ")]
                want = list(b) + [0.0] * (3 - len(b)) + list(a) + [0.0] * (2 - len(a))
            else:
                got = [float(v) for v in note.split("; ")[0].split(", ")]
                want = list(b) + [0.0] * (3 - len(b))
            assert got == pytest.approx(want, rel=1e-5, abs=1e-9), (axis, name, note)
            checked += 1
        gains = re.search(r"\.partner_gain = \{\n(.*?)\n            \}", body, flags=re.S)
        for name, value, note in re.findall(r"\[(\w+)\] = (\S+?)f?,?  /\* .* = (.*) \*/", gains.group(1) if gains else ""):
            assert float(value) == pytest.approx(float(sp.sympify(note).subs(at)), rel=1e-6), (axis, name, note)
            checked += 1
    return checked


@pytest.mark.parametrize("out, prefix", OUTPUTS)
def test_every_coefficient_row_says_its_source_and_the_source_gives_its_numbers(out, prefix):
    _, _, design = default()
    ax = design.axes[0]
    rows = (sum(len(ax.chain.routes[s.name]) for b in ax.banks for s in b.sections)
            + sum(len(b.sections) for b in ax.banks) + sum(d.role != "map" for d in ax.chain.derived))
    if prefix == "fdi_fly_safe":            # the float32 rows of the input map and the table-held partner gains
        rows += sum(d.role == "map" for d in ax.chain.derived) + sum(
            1 for n, _ in ax.update.extras if n.startswith("partner:"))
    assert check_provenance((out / f"{prefix}.c").read_text(), (out / f"{prefix}.h").read_text()) == 2 * rows
    text = (out / f"{prefix}.c").read_text()
    assert "_TERM_R3_MA_THETA_LP] = { " in text and re.search(r"R3_MA_THETA_LP\] = \{[^}]*\},?  /\* (?:[^;]*; )?= -L_g \*/",
                                                                text)


def test_the_checker_refuses_a_row_whose_source_does_not_give_its_numbers():
    text = (F32 / "fdi_fly_safe.c").read_text()
    header = (F32 / "fdi_fly_safe.h").read_text()
    wrong = text.replace("/* = -L_g */", "/* = -L_a */", 1)
    assert wrong != text
    with pytest.raises(AssertionError):
        check_provenance(wrong, header)
    with pytest.raises(AssertionError):
        check_provenance(text.replace("/* = Tustin of D_r1_PS", "/* = D_r1_PS", 1), header)


def test_the_update_names_k_and_the_source_of_every_row():
    text = (F32 / "fdi_fly_safe_update.c").read_text()
    header = (F32 / "fdi_fly_safe.h").read_text()
    K = float(re.search(r"#define FDI_FLY_SAFE_TUSTIN_K (\S+)", header).group(1))
    assert float.fromhex(re.search(r"#define TUSTIN_K (\S+)", text).group(1)) == K
    code = code_of(text)
    ops = re.findall(r"const double t\d+ = ([^;]*);", code)
    assert sum("TUSTIN_K" in op for op in ops) >= 4          # the program multiplies by K by name
    assert not any(K == float.fromhex(h) for op in ops for h in re.findall(r"0x[0-9a-f.]+p[-+]\d+", op))
    rows = re.findall(r"^\s*([ab])\[\w+\]\[0\] = .*?/\* (\w+): (.*) \*/$", text, re.M)
    assert len(rows) == 10 + 5 and all(re.match(r"(\w+: )?= ", note) for _, _, note in rows)
