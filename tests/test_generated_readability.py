"""Generated C a reviewer reads easily (issue 13, part 6): the header's index
macros instead of literal indices, units beside residuals and thresholds, the
decimal value beside every hex float (float32 update) and the real value
beside every q31 integer, and ``design.json`` next to the C: the canonical
description whose SHA-256 is the digest in the header."""
import difflib
import hashlib
import importlib
import json
import re
from functools import lru_cache
from pathlib import Path

import pytest

from codegen.apps.fly_safe import fly_safe_banks
from codegen.c.float32 import render, signal_units
from codegen.c.output import MARKER
from codegen.c.q31 import render_fixed
from codegen.config import load_config
from codegen.discrete.design import design_firmware
from codegen.discrete.qformats import design_fixed

ROOT = Path(__file__).resolve().parent.parent
F32 = ROOT / "generated" / "fly_safe"
Q31 = ROOT / "generated" / "fly_safe_q31"
OUTPUTS = [(F32, "fdi_fly_safe"), (Q31, "fdi_fly_safe_q31")]


@lru_cache(maxsize=None)
def default():
    cfg = load_config()
    banks = fly_safe_banks(cfg)
    return cfg, banks, design_firmware(cfg, banks=banks)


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
    changed = design_firmware(cfg, banks=banks, settings=type(settings)(**{**settings.__dict__,
                                                                          "residuals": residuals}))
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


@pytest.mark.parametrize("out, prefix", OUTPUTS)
def test_no_literal_index_where_the_header_has_a_macro(out, prefix):
    c_text = (out / f"{prefix}.c").read_text()
    assert index_problems(c_text, (out / f"{prefix}.h").read_text()) == []
    # the kernels do index through the macros (the check above is not vacuous)
    assert len(re.findall(rf"st->sig(?:_z[12])?\[{prefix.upper()}_SIG_\w+\]", c_text)) > 40
    assert re.search(rf"\[{prefix.upper()}_RES_R1_PS\] = \S+,  /\* [-0-9.e]* ?A \*/", c_text)


def test_the_update_writes_residual_denominators_through_the_macros():
    code = code_of((F32 / "fdi_fly_safe_update.c").read_text())
    rows = re.findall(r"\ba\[(\w+)\]\[[01]\] =", code)
    assert len(rows) == 2 * 5 and all(r.startswith("FDI_FLY_SAFE_RES_") for r in rows)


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
    rows = re.findall(r"\{ (-?\d+), (-?\d+), (-?\d+) \},?\s*/\* (\w+): (\w+): ([^*]*) \*/", body)
    ax = design.axes[0]
    sections = {s.name: s for b in ax.banks for s in b.sections}
    assert len(rows) == sum(len(ax.chain.routes[s]) for s in sections)
    for *_, residual, signal, reals in rows:
        k = ax.chain.routes[residual].index(signal)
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
