"""The input map's terms and partner gains are derived from the identified
parameters, never copied: the generator computes them from L_a, L_g and the
gimbal geometry, and the on-target update recomputes them, bit for bit the
same (issue 24, "derive, don't copy")."""
from __future__ import annotations

import ctypes
import subprocess
from pathlib import Path

import numpy as np
import pytest

from codegen.apps.fly_safe import fly_safe_design
from codegen.apps.gimbal import stroke_map
from codegen.c import update
from codegen.c.build_rules import FLAGS
from codegen.config import ConfigError, load_config

ROOT = Path(__file__).resolve().parent.parent
GEN = ROOT / "generated" / "fly_safe"
CONFIG = ROOT / "configs" / "fly_safe.toml"
GEOMETRY = {"h": 0.05, "l_0": 0.30}


def _map(design, axis):
    ax = next(a for a in design.axes if a.name == axis)
    return next(d.section for d in ax.chain.derived if d.role == "map")


def _with_lever_arm(tmp_path, axis, value):
    text = CONFIG.read_text()
    head = f"[axes.{axis}.identified]"
    start = text.index(head)
    line = next(ln for ln in text[start:].splitlines() if ln.startswith("L_a = "))
    i = text.index(line, start)
    path = tmp_path / f"{axis}_L_a.toml"
    path.write_text(text[:i] + f"L_a = {value!r}" + text[i + len(line):])
    return load_config(path)


@pytest.fixture(scope="module")
def moved(tmp_path_factory):
    """The Fly Safe design with the pitch lever arm at 0.16 m (identified 0.15 m)."""
    return fly_safe_design(_with_lever_arm(tmp_path_factory.mktemp("la"), "pitch", 0.16))


def test_the_configuration_holds_no_copied_map_numbers():
    spec = load_config().fdi.input_maps["beta"]
    assert spec["terms"] is None and spec["derive"][0] == "gimbal_stroke"
    assert all(isinstance(g, (str, int, float)) for gains in spec["partner"].values() for _, g in gains)
    assert {g for gains in spec["partner"].values() for r, g in gains if r != "beta"} == {"1/L_a", "L_g/L_a"}


def test_the_generator_derives_the_map_from_each_axis_lever_arm(moved):
    base = fly_safe_design(load_config())
    for axis, L_a in (("pitch", 0.16), ("yaw", 0.15)):
        derived = {(p, q): c for c, p, q in stroke_map(axis, L_a, **GEOMETRY)}
        got = {(p, q): c for c, p, q in _map(moved, axis).terms}
        assert got == pytest.approx(derived, rel=1e-14, abs=0)
    # only the L_a term moved, on the pitch axis only
    before, after = (dict(((p, q), c) for c, p, q in _map(d, "pitch").terms) for d in (base, moved))
    assert before[(2, 0)] != after[(2, 0)] and before[(3, 0)] == after[(3, 0)]
    assert _map(base, "yaw").terms == _map(moved, "yaw").terms
    # yaw's partner reads pitch's stroke sensors: their gains follow the pitch lever arm
    L_g = load_config().axes["pitch"]["L_g"]
    gains = dict(_map(moved, "yaw").partner)
    assert gains == {"beta": 1.0, "y_a": pytest.approx(1 / 0.16, rel=1e-15),
                     "theta": pytest.approx(L_g / 0.16, rel=1e-15)}
    assert dict(_map(moved, "pitch").partner)["y_a"] == pytest.approx(1 / 0.15, rel=1e-15)


def _table_floats(lib, u, axis, words):
    out = []
    for j in words:
        r = ctypes.c_uint32(0)
        assert lib.fdi_fly_safe_update_word(u, 0x8000 + axis * 0x800 + j, 0, ctypes.byref(r))
        out.append(r.value)
    return np.array(out, np.uint32).view(np.float32)


def test_the_on_target_update_recomputes_the_map_bit_for_bit(tmp_path, moved):
    lib_path = tmp_path / "libupd.so"
    subprocess.run(["gcc", *FLAGS["strict"], *FLAGS["host"], "-fPIC", "-shared", "-o", str(lib_path),
                    str(GEN / "fdi_fly_safe.c"), str(GEN / "fdi_fly_safe_update.c")], check=True)
    lib = ctypes.CDLL(str(lib_path))
    lib.fdi_fly_safe_update_size.restype = ctypes.c_uint32
    lib.fdi_fly_safe_update_apply.restype = ctypes.c_uint32
    lib.fdi_fly_safe_update_word.restype = ctypes.c_uint32
    lib.fdi_fly_safe_update_word.argtypes = [ctypes.c_void_p, ctypes.c_uint32, ctypes.c_uint32,
                                             ctypes.POINTER(ctypes.c_uint32)]
    u = ctypes.create_string_buffer(int(lib.fdi_fly_safe_update_size()))
    lib.fdi_fly_safe_update_init(u)
    base = fly_safe_design(load_config())
    ax = base.axes[0]
    n_raw = len(ax.chain.raw_inputs)
    d = next(i for i, x in enumerate(ax.chain.derived) if x.role == "map")
    n_der = len(ax.chain.derived)
    map_words = [2 * n_raw + 5 * d + j for j in range(len(ax.chain.derived[d].section.terms))]
    gain_words = [2 * n_raw + 5 * n_der + k for k in range(2)]
    before_yaw = _table_floats(lib, u, 1, map_words + gain_words)
    names = ax.update.inputs
    values = dict(load_config().axes["pitch"], L_a=0.16)
    p = (ctypes.c_double * len(names))(*[values[n] for n in names])
    assert update.RESULTS[lib.fdi_fly_safe_update_apply(u, 0, p)] == "applied"
    lib.fdi_fly_safe_update_begin_step(u)
    terms = _table_floats(lib, u, 0, map_words)
    expected = np.array([c for c, _, _ in _map(moved, "pitch").terms], np.float64).astype(np.float32)
    assert terms.tobytes() == expected.tobytes()
    gains = _table_floats(lib, u, 0, gain_words)       # pitch's readings in yaw's map
    expected = np.array([g for r, g in _map(moved, "yaw").partner if r != "beta"], np.float64).astype(np.float32)
    assert gains.tobytes() == expected.tobytes()
    assert _table_floats(lib, u, 1, map_words + gain_words).tobytes() == before_yaw.tobytes()


@pytest.mark.parametrize("edit, words", [
    (lambda t: t.replace('derive = "gimbal_stroke"', 'derive = "gimbal"'), ["derive", "unknown derivation 'gimbal'"]),
    (lambda t: t.replace("geometry = { h = 0.05, l_0 = 0.30 }", "geometry = { l_0 = 0.30 }"), ["needs ['h']"]),
    (lambda t: t.replace('y_a = "1/L_a", theta', 'y_a = "1/L_x", theta', 1), ["partner.pitch.y_a", "L_x"]),
    (lambda t: t.replace('derive = "gimbal_stroke"', 'derive = "gimbal_stroke"\npitch = [[0.1, 2, 0]]'),
     ["derived terms", "pitch"]),
])
def test_bad_derivations_name_the_key(tmp_path, edit, words):
    path = tmp_path / "bad.toml"
    path.write_text(edit(CONFIG.read_text()))
    with pytest.raises(ConfigError) as err:
        fly_safe_design(load_config(path))
    assert all(w in str(err.value) for w in words), str(err.value)
