"""Input maps ([fdi.input_maps]): the gimbal's stroke polynomial, its closed
form against the exact kinematics, the map in both references and C builds
with both axes moving, and bad configurations named by key."""
import math

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
import pytest
import sympy as sp
from config_edits import assert_config_refused

from codegen.apps.fly_safe import fly_safe_design
from codegen.apps.gimbal import stroke_map
from codegen.config import ConfigError, load_config
from tvcfdi.fly_safe_firmware import main as generate_firmware
from sim_harness.sim.config import load_config as load_sim_config
from sim_harness.sim.plant import build_plant
from sim_harness.sim.simulator import simulate
from sim_harness.verify.reference import firmware_inputs, run_float64

from test_noise_test import CONFIG

GEOMETRY = {"L_a": 0.15, "h": 0.05, "l_0": 0.30}


@pytest.mark.parametrize("axis", ["pitch", "yaw"])
def test_closed_form_is_the_series_of_the_kinematics(axis):
    """stroke_map's coefficients are the third-order Taylor terms of |R p - a| - l_0 (sympy)."""
    bp, by, e = sp.symbols("beta_p beta_y epsilon", real=True)
    L, h, l0 = (sp.Rational(str(GEOMETRY[k])) for k in ("L_a", "h", "l_0"))
    cp, spn, cb, sb = sp.cos(bp), sp.sin(bp), sp.cos(by), sp.sin(by)
    R = sp.Matrix([[cp, spn * sb, spn * cb], [0, cb, -sb], [-spn, cp * sb, cp * cb]])
    p = sp.Matrix([L, 0, -h] if axis == "pitch" else [0, -L, -h])
    d = R * p - (p + sp.Matrix([0, 0, l0]))
    s = (sp.sqrt(d.dot(d)) - l0).subs({bp: e * bp, by: e * by})
    series = sp.expand(sp.series(s, e, 0, 4).removeO().subs(e, 1) / L)
    own, other = (bp, by) if axis == "pitch" else (by, bp)
    poly = sp.Poly(series, own, other)
    expected = {m: float(c) for m, c in zip(poly.monoms(), poly.coeffs()) if abs(float(c)) > 1e-15}
    assert expected.pop((1, 0)) == pytest.approx(1.0)
    got = {(p_, q): c for c, p_, q in stroke_map(axis, **GEOMETRY)}
    assert got.keys() == expected.keys()
    assert all(got[k] == pytest.approx(expected[k], rel=1e-12) for k in got)


def test_the_map_removes_the_kinematic_error_of_the_simulated_gimbal():
    """Over +-9.5 deg on both axes the bench twin's exact strokes differ from L_a beta
    by > 5 mrad; through the map by < 0.3 mrad (bench geometry at the identified L_a)."""
    cfg = load_sim_config(None, {"axes.pitch.bench.L_a": 0.15, "axes.yaw.bench.L_a": 0.15})
    plant = build_plant(cfg, {"pitch": "position", "yaw": "position"})
    g = np.radians(np.linspace(-9.5, 9.5, 39))
    P, Y = np.meshgrid(g, g, indexing="ij")
    beta = np.column_stack([P.ravel(), Y.ravel()])
    strokes = np.asarray(plant.strokes(beta)[0]).reshape(-1, 2)
    for k, axis in enumerate(("pitch", "yaw")):
        x, o = beta[:, k], beta[:, 1 - k]
        mapped = x + sum(c * x ** p * o ** q for c, p, q in stroke_map(axis, **GEOMETRY))
        exact = strokes[:, k] / 0.15
        assert np.abs(exact - x).max() > 5e-3
        assert np.abs(exact - mapped).max() < 3e-4


def test_default_configuration_derives_the_terms():
    maps = fly_safe_design(load_config())
    for ax in maps.axes:
        m = next(d.section for d in ax.chain.derived if d.role == "map")
        derived = {(p, q): c for c, p, q in stroke_map(ax.name, **GEOMETRY)}
        assert {(p, q): c for c, p, q in m.terms} == pytest.approx(derived, rel=1e-14)


def literal_map_config(text=None):
    """The configuration with the beta map written out as numbers per axis (the
    form a bench without a derivation uses), the terms the derivation gives."""
    text = text or CONFIG.read_text()
    start = text.index('derive = "gimbal_stroke"')
    end = text.index("\n", text.index("geometry = {", start)) + 1
    rows = {a: [[c, p, q] for c, p, q in stroke_map(a, **GEOMETRY)] for a in ("pitch", "yaw")}
    literal = "".join(f"{a} = {rows[a]!r}\n" for a in rows)
    text = text[:start] + literal + text[end:]
    return text.replace('y_a = "1/L_a", theta = "L_g/L_a"', "y_a = 6.6666667, theta = 0.014")


def test_literal_terms_give_the_derived_design_to_float32():
    """A map written out as numbers is read as the derivation's: same float32 table."""
    import tempfile
    from pathlib import Path
    path = Path(tempfile.mkdtemp()) / "literal.toml"
    path.write_text(literal_map_config())
    a, b = fly_safe_design(load_config()), fly_safe_design(load_config(path))
    for x, y in zip(a.axes, b.axes):
        mx, my = (next(d.section for d in ax.chain.derived if d.role == "map") for ax in (x, y))
        assert mx.coefficients32().tobytes() == my.coefficients32().tobytes()
        assert [np.float32(g) for _, g in mx.partner] == [np.float32(g) for _, g in my.partner]


def test_map_lowers_the_envelope_floor_of_the_beta_residuals(tmp_path):
    """+-9 deg steps on both axes: the sustained fault-free peak (the level |r|
    stays above for 30 samples) of r2_MA and r1p_MA with the map is below half
    of what the same design gives without it."""
    text = CONFIG.read_text()
    start = text.index("[fdi.input_maps.beta]")
    end = text.index("\n[", start + 1)
    plain = tmp_path / "no_map.toml"
    plain.write_text((text[:start] + text[end + 1:]).replace('signal = "beta_map"', 'signal = "beta"'))
    log = simulate(None, experiment="step", seed=7, progress=False, axes=("pitch", "yaw"),
                   profile_params={"amplitudes_deg": [8.5, 9.0]})
    peaks = []
    for design in (fly_safe_design(load_config()), fly_safe_design(load_config(plain))):
        res = run_float64(design, firmware_inputs(design, log)).residuals
        cols = [j for j, (_, _, r) in enumerate(design.residuals) if r in ("r2_MA", "r1p_MA")]
        held = sliding_window_view(np.abs(res[1000:, cols]), 30, axis=0).min(axis=-1)
        peaks.append(held.max(axis=0))
    assert np.all(peaks[0] < 0.5 * peaks[1]), peaks


@pytest.mark.parametrize("terms, words", [
    ("[[0.1, 2]]", ["input_maps.beta.pitch[0]", "[coef, p, q]"]),
    ("[[0.1, 4, 0]]", ["input_maps.beta.pitch[0][1]"]),
    ("[[0.1, 0, 0]]", ["input_maps.beta.pitch[0]", "1 <= p + q"]),
    ("[[0.1, 2, 0], [0.2, 2, 0]]", ["input_maps.beta.pitch[1]", "twice"]),
    ("[[1e999, 2, 0]]", ["input_maps.beta.pitch[0][0]"]),
    ("[]", ["input_maps.beta.pitch", "1 to 5"]),
])
def test_bad_terms_name_the_key(tmp_path, capsys, terms, words):
    text = literal_map_config()
    line = next(ln for ln in text.splitlines() if ln.startswith("pitch = [["))
    assert_config_refused(tmp_path, capsys, text.replace(line, f"pitch = {terms}"), words)


def test_a_map_that_leaves_out_an_axis_is_refused(tmp_path, capsys):
    text = literal_map_config()
    drop = [ln for ln in text.splitlines() if ln.startswith(("yaw = [[", "partner = { pitch"))]
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace(drop[0] + "\n", "").replace(drop[1] + "\n", ""))
    load_config(bad)  # per-key checks pass; the design names the missing axis
    with pytest.raises(ConfigError, match=r"input_maps\.beta.*axes \['pitch'\]"):
        fly_safe_design(load_config(bad))
    out = tmp_path / "out"
    assert generate_firmware(["--config", str(bad), "--out", str(out)]) == 2
    assert "Traceback" not in capsys.readouterr().err and not out.exists()


def test_float32_map_is_the_c_order():
    """The reference evaluates x + c m term by term in float32, as the C does."""
    from codegen.discrete.signal_chain import InputMap
    from sim_harness.verify.reference import input_map
    m = InputMap("beta_map", "beta", tuple(stroke_map("yaw", **GEOMETRY)))
    x = np.float32(math.radians(8.7))
    o = np.float32(math.radians(-6.1))
    y = x
    for c, p, q in m.terms:
        mono = {(2, 0): x * x, (0, 2): o * o, (3, 0): (x * x) * x, (1, 2): x * (o * o)}[(p, q)]
        y = np.float32(y + np.float32(c) * mono)
    got = input_map(m, np.array([x]), np.array([o]), np.float32)[0]
    assert got.tobytes() == y.tobytes()


def _cross_effect(config_path):
    """Largest change of yaw's r2_MA / r1p_MA, in units of their floors, that a
    5 deg bias on pitch's beta causes (both axes moving, same seed)."""
    design = fly_safe_design(load_config(config_path))
    fault = {"scenario": {"name": "x", "experiment": "sine", "mode": "virtual"},
             "fault": [{"axis": "pitch", "signal": "beta", "type": "bias", "magnitude": 5.0, "unit": "deg",
                        "start_s": 3.0}]}
    runs = [run_float64(design, firmware_inputs(design, simulate(
        None, experiment="sine", seed=3, progress=False, axes=("pitch", "yaw"), duration=8.0, scenario=s)))
        .residuals for s in (None, fault)]
    cols = [j for j, (a, _, r) in enumerate(design.residuals) if a == "yaw" and r in ("r2_MA", "r1p_MA")]
    floors = np.array([design.threshold("yaw", design.residuals[j][2]) for j in cols])
    return (np.abs(runs[1][:, cols] - runs[0][:, cols]).max(axis=0) / floors).max()


def test_a_faulty_sensor_of_one_axis_does_not_reach_the_other(tmp_path):
    """The partner is the median of the other axis's beta, y_a and theta: a pitch beta
    bias moves yaw's residuals by < 5 % of their floors; with beta alone as the
    partner it moves them by more than a third."""
    text = CONFIG.read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("partner = { pitch"))
    beta_only = tmp_path / "beta_only.toml"
    beta_only.write_text(text.replace(line + "\n", ""))
    assert _cross_effect(CONFIG) < 0.05
    assert _cross_effect(beta_only) > 0.33


@pytest.mark.parametrize("partner, words", [
    ("{ pitch = { beta = 1.0, y_a = 6.7 }, yaw = { beta = 1.0 } }", ["input_maps.beta.partner.pitch", "three"]),
    ("{ roll = { beta = 1.0 } }", ["input_maps.beta.partner.roll", "no terms"]),
    ("{ pitch = { beta = nan } }", ["input_maps.beta.partner.pitch.beta"]),
])
def test_bad_partners_name_the_key(tmp_path, capsys, partner, words):
    text = CONFIG.read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("partner = { pitch"))
    assert_config_refused(tmp_path, capsys, text.replace(line, f"partner = {partner}"), words)


def test_a_partner_reading_the_fdi_does_not_read_is_refused(tmp_path):
    text = CONFIG.read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("partner = { pitch"))
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace(line, "partner = { pitch = { gyro = 1.0 } }"))
    with pytest.raises(ConfigError, match=r"input_maps\.beta\]\.partner\.pitch: \['gyro'\]"):
        fly_safe_design(load_config(bad))
