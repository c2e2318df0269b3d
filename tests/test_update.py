"""Coefficient update from physical parameters (codegen.discrete.coefficients, issue 7 part 4):
the canonical double program equals exact re-synthesis, the generated C update
gives the Python generator's float32 coefficients bit for bit, and refused
parameters leave the table unchanged."""
from __future__ import annotations

import ctypes
import math
import subprocess
from dataclasses import replace
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from codegen.apps.fly_safe import fly_safe_design
from codegen.c import update
from codegen.c.common import write
from codegen.c.build_rules import FLAGS
from codegen.c.float32 import render
from codegen.config import AXIS_PARAMETERS, load_config
from codegen.discrete import coefficients
from codegen.discrete.discretize import tustin_row
from codegen.identify.report import identified_table, replace_table

ROOT = Path(__file__).resolve().parent.parent
GEN = ROOT / "generated" / "fly_safe"
P = "fdi_fly_safe"


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.fixture(scope="module")
def design(cfg):
    return fly_safe_design(cfg)


def perturbed(cfg, axis, rng, spread=0.3):
    """Parameters of ``axis`` each scaled by a log-uniform factor in [1/(1+s), 1+s] (eta <= 1)."""
    out = {}
    for n, v in cfg.axes[axis].items():
        out[n] = v * math.exp(rng.uniform(-1, 1) * math.log1p(spread))
    out["eta"] = min(out["eta"], 1.0)
    return out


def table_of(design, axis):
    """(term_b, res_a) float32 of an axis of a design, in the C table order."""
    ax = next(a for a in design.axes if a.name == axis)
    secs = [s for b in ax.banks for s in b.sections]
    return (np.concatenate([s.float32()[0] for s in secs]), np.array([s.float32()[1] for s in secs]))


def edited_params_file(tmp_path, cfg, axis, values):
    """A params.toml as `tvcfdi identify` writes it, with ``values`` for ``axis``."""
    text = cfg.path.read_text()
    path = tmp_path / "params.toml"
    path.write_text(replace_table(text, f"axes.{axis}.identified", identified_table(axis, values, [])))
    return path


def test_generated_table_comes_from_the_program(design, cfg):
    for ax in design.axes:
        b32, a32 = table_of(design, ax.name)
        tb, ta, verdict = coefficients.float32_table(ax.update, cfg.axes[ax.name])
        assert verdict == coefficients.OK
        assert tb.tobytes() == b32.tobytes() and ta.tobytes() == a32.tobytes()
        assert [s[0] for s in ax.update.sections] == [s.name for b in ax.banks for s in b.sections]
        assert dict(ax.parameters) == cfg.axes[ax.name]


def test_update_equals_resynthesis_from_an_edited_params_file(design, cfg, tmp_path):
    rng = np.random.default_rng(7)
    values = perturbed(cfg, "yaw", rng)
    new_cfg = load_config(edited_params_file(tmp_path, cfg, "yaw", values))
    assert new_cfg.axes["yaw"] == values
    fresh = fly_safe_design(new_cfg)                 # synthesis from scratch
    ax = next(a for a in design.axes if a.name == "yaw")
    tb, ta, verdict = coefficients.float32_table(ax.update, values)   # the old design's program, new values
    b32, a32 = table_of(fresh, "yaw")
    assert verdict == coefficients.OK
    assert tb.tobytes() == b32.tobytes() and ta.tobytes() == a32.tobytes()
    # and the re-synthesised doubles agree with exact-fraction Tustin within 4 ulp
    for b in next(a for a in fresh.axes if a.name == "yaw").banks:
        for sec, f in zip(b.sections, _filters(new_cfg, "yaw", b.name)):
            from codegen.discrete.discretize import discretize_filter
            ref = discretize_filter(f, Fraction(1, 1000), "tustin", Fraction(2000))
            assert_close(sec.b, sec.a, ref.b, ref.a, sec.name)


def assert_close(b, a, eb, ea, name):
    """Doubles of the program vs exact values: within 1e-14 of the section's largest
    coefficient (the Tustin sums cancel terms of size K^2 = 4e6 down to ~1)."""
    got = [c for r in b for c in r] + list(a)
    want = [float(c) for r in eb for c in r] + [float(c) for c in ea]
    scale = max(1.0, *map(abs, want))
    assert all(abs(x - y) <= 1e-14 * scale for x, y in zip(got, want)), (name, got, want)


def _filters(cfg, axis, bank):
    from codegen.apps.fly_safe import fly_safe_banks
    return list(fly_safe_banks(cfg, axes=[axis])[axis][bank])


def test_program_matches_exact_tustin_on_random_parameters(design, cfg):
    """The double program vs the exact rational map of the closed form, at new values."""
    import sympy as sp
    rng = np.random.default_rng(3)
    ax = design.axes[0]
    filters = {f.name: f for f in _filters(cfg, ax.name, "power_stage") + _filters(cfg, ax.name, "mechanical")}
    for _ in range(5):
        values = perturbed(cfg, ax.name, rng)
        out = coefficients.execute(ax.update, values)
        for name, (b, a) in out.items():
            f = filters[name]
            subs = {sym: sp.Rational(repr(values[str(sym)])) if str(sym) in values else par.value
                    for sym, par in f.model.parameters.items()}
            keep = [k for k, n in enumerate(f.inputs) if n in f.used_inputs]
            eb, ea = tustin_row([[sp.sympify(c).subs(subs) for c in f.numerators[k]] for k in keep],
                                [sp.sympify(c).subs(subs) for c in f.denominator], Fraction(2000))
            assert_close(b, a, eb, ea, name)


def test_refusals_in_python():
    cfg = load_config()
    prog = fly_safe_design(cfg).axes[0].update
    vals = dict(cfg.axes["pitch"])
    assert coefficients.float32_table(prog, dict(vals, k_s=-vals["k_s"]))[2] == coefficients.UNSTABLE
    assert coefficients.float32_table(prog, dict(vals, k_t=math.nan))[2] == coefficients.NONFINITE   # unused, still refused
    assert coefficients.float32_table(prog, dict(vals, J_e=0.0))[2] == coefficients.NONFINITE
    assert coefficients.float32_table(prog, dict(vals, L_g=1e39))[2] == coefficients.NONFINITE    # beyond FLT_MAX
    assert coefficients.stable(1.9, -0.95) and not coefficients.stable(2.0, -1.0) and not coefficients.stable(0.0, 0.999)


def test_update_files_are_emitted_and_build_warning_free(design, tmp_path):
    files = render(design)
    assert {f"{P}_update.h", f"{P}_update.c"} <= set(files)
    for name in (f"{P}_update.h", f"{P}_update.c"):
        assert (GEN / name).read_text() == files[name], f"generated/fly_safe/{name} is stale"
    write(files, tmp_path)
    cmds = [["gcc", *FLAGS["strict"], *FLAGS["host"], "-c", str(tmp_path / f"{P}_update.c"), "-o",
             str(tmp_path / "u.o")]]
    import shutil
    if shutil.which("arm-none-eabi-gcc"):
        cmds.append(["arm-none-eabi-gcc", *FLAGS["strict"], *FLAGS["m7"], "-c", str(tmp_path / f"{P}_update.c"),
                     "-o", str(tmp_path / "u_m7.o")])
    for cmd in cmds:
        res = subprocess.run(cmd, capture_output=True, text=True, check=False)
        assert res.returncode == 0 and not res.stderr, res.stderr


class HostUpdate:
    """ctypes on fdi_fly_safe.c + fdi_fly_safe_update.c (host gcc, -ffp-contract=off)."""

    def __init__(self, directory, design):
        lib = Path(directory) / "libupd.so"
        subprocess.run(["gcc", *FLAGS["strict"], *FLAGS["host"], "-fPIC", "-shared", "-o", str(lib),
                        str(GEN / f"{P}.c"), str(GEN / f"{P}_update.c")], check=True)
        self.lib = ctypes.CDLL(str(lib))
        self.lib.fdi_fly_safe_update_size.restype = ctypes.c_uint32
        self.lib.fdi_fly_safe_update_apply.restype = ctypes.c_uint32
        self.lib.fdi_fly_safe_update_word.restype = ctypes.c_uint32
        self.lib.fdi_fly_safe_update_word.argtypes = [ctypes.c_void_p, ctypes.c_uint32, ctypes.c_uint32,
                                                      ctypes.POINTER(ctypes.c_uint32)]
        self.u = ctypes.create_string_buffer(int(self.lib.fdi_fly_safe_update_size()))
        self.lib.fdi_fly_safe_update_init(self.u)
        self.names = design.axes[0].update.inputs
        self.term_b, self.res_a, _ = update.table_layout(design)
        self.n_terms = design.axes[0].update.n_terms
        self.n_res = len(design.axes[0].update.sections)

    def apply(self, axis, values):
        p = (ctypes.c_double * len(self.names))(*[values[n] for n in self.names])
        return update.RESULTS[self.lib.fdi_fly_safe_update_apply(self.u, axis, p)]

    def word(self, index, value=0):
        r = ctypes.c_uint32(0)
        has = self.lib.fdi_fly_safe_update_word(self.u, index, value, ctypes.byref(r))
        return r.value if has else None

    def begin_step(self):
        self.lib.fdi_fly_safe_update_begin_step(self.u)

    def check(self, steps):
        """``steps`` calls of the post-update check on a quiet FDI (counters 0, every bank healthy)."""
        self.lib.fdi_fly_safe_state_size.restype = ctypes.c_uint32
        fdi = ctypes.create_string_buffer(int(self.lib.fdi_fly_safe_state_size()))
        status = (ctypes.c_uint32 * 4)()
        for _ in range(steps):
            self.lib.fdi_fly_safe_update_check(self.u, fdi, status)

    def table(self, axis):
        words = [self.word(0x8000 + axis * 0x800 + j) for j in range(self.term_b, self.res_a + 2 * self.n_res)]
        f = np.array(words, np.uint32).view(np.float32)
        return f[:3 * self.n_terms].reshape(-1, 3), f[3 * self.n_terms:].reshape(-1, 2)

    def counters(self):
        return {n: self.word(0x4000 + k) for k, n in enumerate(update.RESULTS)}


@pytest.fixture(scope="module")
def host(design, tmp_path_factory):
    return HostUpdate(tmp_path_factory.mktemp("upd"), design)


def test_c_update_is_bit_identical_to_the_python_generator(host, design, cfg):
    rng = np.random.default_rng(11)
    prog = design.axes[0].update
    n_ok = 0
    for k in range(300):
        axis = k % 2
        name = design.axes[axis].name
        values = perturbed(cfg, name, rng, spread=1.0 if k % 3 else 0.2)
        tb, ta, verdict = coefficients.float32_table(prog, values)
        got = host.apply(axis, values)
        host.begin_step()
        assert got == {"ok": "applied"}.get(verdict, verdict)
        if verdict == coefficients.OK:
            n_ok += 1
            b, a = host.table(axis)
            assert b.tobytes() == tb.tobytes() and a.tobytes() == ta.tobytes(), k
    assert n_ok > 250


def test_c_refuses_and_keeps_the_old_coefficients(host, design, cfg):
    values = dict(cfg.axes["pitch"])
    assert host.apply(0, values) == "applied"
    host.begin_step()
    before = host.table(0)
    c0 = host.counters()
    for bad, why in ((dict(values, k_s=-values["k_s"]), "unstable"), (dict(values, b_e=-50.0), "unstable"),
                     (dict(values, J_e=math.inf), "nonfinite"), (dict(values, L_m=0.0), "nonfinite"),
                     (dict(values, eta=math.nan), "nonfinite")):
        assert host.apply(0, bad) == why
        host.begin_step()
        after = host.table(0)
        assert after[0].tobytes() == before[0].tobytes() and after[1].tobytes() == before[1].tobytes()
    c1 = host.counters()
    assert c1["unstable"] - c0["unstable"] == 2 and c1["nonfinite"] - c0["nonfinite"] == 3
    assert c1["applied"] == c0["applied"]


def test_record_protocol_crc_version_incomplete(host, design, cfg):
    names = design.axes[0].update.inputs
    rng = np.random.default_rng(5)
    values = {n: v * (1 + rng.uniform(*design.settings.update_limits[n])) for n, v in cfg.axes["yaw"].items()}
    values["eta"] = min(values["eta"], 1.0)          # a plausible record ([fdi.update_limits])
    words = update.record_words(1, values, names, revision=7)
    assert len(words) == 3 + 2 * len(names)

    def send(ws, skip=()):
        for i, w in enumerate(ws[:-1]):
            if i not in skip:
                assert host.word(i, w) is None
        return update.RESULTS[host.word(len(ws) - 1, ws[-1])]

    c0 = host.counters()
    before = host.table(1)
    assert send(words[:-1] + [words[-1] ^ 1]) == "crc"
    assert send(update.record_words(1, values, names, version=1)) == "version"   # the record without revision
    assert send(update.record_words(7, values, names)) == "version"        # no such axis
    assert send(words, skip=(3,)) == "incomplete"
    host.begin_step()
    assert host.table(1)[0].tobytes() == before[0].tobytes()
    bad = dict(values, k_e=-1e6, k_s=-1e5)
    assert send(update.record_words(1, bad, names, revision=8)) == "implausible"   # k_s > 0 by physics
    assert send(update.record_words(1, dict(values, L_g=0.0, L_a=0.0), names, revision=8)) == "implausible"
    assert host.word(0x3000) == 0xFFFFFFFF
    c1 = host.counters()
    assert {k: c1[k] - c0[k] for k in c1} == dict.fromkeys(update.RESULTS, 0) | {
        "crc": 1, "version": 2, "incomplete": 1, "index": 1, "implausible": 2}
    assert send(words) == "applied"
    assert send(words) == "rollback"                           # the same revision again
    assert send(update.record_words(1, values, names, revision=6)) == "rollback"   # an older one
    host.begin_step()
    assert host.table(1)[0].tobytes() == before[0].tobytes()   # not before the check's reference window
    ref_n, _, _ = update.check_windows(design)
    assert host.word(update.REG_CHECK + 1) == update.CHECK_PHASES.index("reference") | (ref_n << 16)
    host.check(ref_n)
    host.begin_step()
    assert host.word(update.REG_CHECK + 1) & 0xF == update.CHECK_PHASES.index("probation")
    tb, ta, _ = coefficients.float32_table(design.axes[1].update, values)
    b, a = host.table(1)
    assert b.tobytes() == tb.tobytes() and a.tobytes() == ta.tobytes()


def test_generated_update_names_every_parameter(design):
    assert design.axes[0].update.inputs == tuple(AXIS_PARAMETERS)
    text = (GEN / f"{P}_update.h").read_text()
    assert all(f"double {n};" in text for n in AXIS_PARAMETERS)
    assert replace(design.axes[0].update) == design.axes[1].update
