"""FDIModel constructors, exactness and errors; the bench configuration loader."""
import control
import pytest
import sympy as sp

from codegen import FDIModel, ModelError, synthesize
from codegen.apps.fly_safe import P, power_stage
from codegen.config import ConfigError, load_config

s = sp.Symbol("s")


def test_from_ss_takes_floats_as_exact_decimals():
    m = FDIModel.from_ss([[-0.1]], [[1]], None, [[0]], [[1]], Df=[[1]])
    assert m.ss[0][0, 0] == sp.Rational(-1, 10)
    assert m.md == 0 and m.mu == 1 and m.mf == 1


def test_from_ss_without_controls_or_disturbances():
    m = FDIModel.from_ss([[-1]], None, None, [[1, 0]], [[1], [1]], Df=[[0, 0], [0, 1]])
    assert (m.mu, m.md, m.mf, m.p) == (0, 0, 2, 2)
    bank = synthesize(m, [[0, 1]])
    assert bank[0].used_inputs == ("y1", "y2")


def test_transfer_matrix_of_state_space_matches_direct_inverse():
    m = power_stage()
    A, B, C, D = m.ss
    direct = (C * (s * sp.eye(2) - A).inv() * B + D).applyfunc(sp.cancel)
    assert all(sp.cancel(a - b) == 0 for a, b in zip(m.G, direct))


def test_from_tf_realisation_reproduces_the_transfer_matrix():
    a = sp.Symbol("a", positive=True)
    Gu = sp.Matrix([1 / (s + a), 2 / (s + 3)])
    Gf = sp.Matrix([[1, s / (s + 1)], [0, 1]])
    m = FDIModel.from_tf(Gu, None, Gf, s, parameters={"a": 2})
    A, B, C, D = m.ss
    n = A.shape[0]
    G = (C * (s * sp.eye(n) - A).inv() * B + D).applyfunc(sp.cancel)
    assert all(sp.cancel(x - y) == 0 for x, y in zip(G, Gu.row_join(Gf)))


def test_from_control_state_space_and_transfer_function():
    ss = control.ss([[-1.0]], [[1.0, 0.5, 0.0]], [[1.0], [1.0]], [[0, 0, 1.0], [0, 0, 0]])
    m = FDIModel.from_control(ss, controls=["u"], disturbances=["d"], faults=["f"])
    assert (m.mu, m.md, m.mf) == (1, 1, 1)
    assert sp.cancel(m.block("disturbance")[0] - sp.Rational(1, 2) / (s + 1)) == 0
    tf = control.tf([[[1.0], [1.0]], [[1.0], [0.0]]], [[[1.0, 2.0], [1.0]], [[1.0, 2.0], [1.0]]])
    m2 = FDIModel.from_control(tf, controls=["u"], faults=["f"])
    assert m2.p == 2 and sp.cancel(m2.Gu[0] - 1 / (s + 2)) == 0
    with pytest.raises(ModelError, match="2 inputs"):
        FDIModel.from_control(tf, controls=["u"], faults=["f", "g"])


@pytest.mark.parametrize("kwargs, message", [
    (dict(A=[[1, 2]], C=[[1]]), "not square"),
    (dict(A=[[-1]], C=[[1, 0]]), "C: shape"),
    (dict(A=[[-1]], C=[[1]], Bf=[[1], [2]]), "Bf: shape"),
    (dict(A=[[-1]], C=[[1]], Bf=[[float("nan")]]), "not a finite number"),
])
def test_bad_state_space_is_refused_with_the_field(kwargs, message):
    args = dict(A=[[-1]], Bu=None, Bd=None, Bf=[[1]], C=[[1]])
    args.update(kwargs)
    with pytest.raises(ModelError, match=message):
        FDIModel.from_ss(args.pop("A"), args.pop("Bu"), args.pop("Bd"), args.pop("Bf"), args.pop("C"))


def test_improper_noise_and_duplicate_and_faultless_models_are_refused():
    with pytest.raises(ModelError, match="not proper"):
        FDIModel.from_tf(None, None, sp.Matrix([[1]]), s, Gw=sp.Matrix([[s]]))
    with pytest.raises(ModelError, match="used twice"):
        FDIModel.from_ss([[-1]], [[1]], None, [[1]], [[1]], controls=["x"], outputs=["x"])
    with pytest.raises(ModelError, match="no fault"):
        FDIModel.from_ss([[-1]], [[1]], None, None, [[1]])


def test_sensor_fault_detection_of_columns():
    m = power_stage()
    assert m.sensor_fault_output("f2_PS") == 0
    assert m.sensor_fault_output("f1_PS") is None
    with pytest.raises(ModelError, match="no fault 'f9'"):
        m.fault_index("f9")


def test_with_values_changes_values_not_structure():
    m = power_stage()
    m2 = m.with_values({"L_m": 2e-3})
    assert m2.parameters[P["L_m"]].value == sp.Rational(1, 500)
    assert m.parameters[P["L_m"]].value is None
    with pytest.raises(ModelError, match="no parameter"):
        m.with_values({"nope": 1})


def test_default_config_loads_with_both_axes():
    cfg = load_config()
    assert set(cfg.axes) == {"pitch", "yaw"}
    assert cfg.sample_time == pytest.approx(1e-3)
    assert cfg.axes["pitch"]["K_i"] == 2000.0


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace("K_i = 2000.0", 'K_i = "fast"'), "K_i: 'fast' is not a number"),
    (lambda t: t.replace("K_i = 2000.0\n", "", 1), "missing 'K_i'"),
    (lambda t: t.replace("J_e = 0.85", "J_e = -0.85"), "J_e"),
    (lambda t: t.replace("sample_rate_hz = 1000.0", "sample_rate_hz = 80.0"), "Nyquist"),
    (lambda t: t.replace("[axes.pitch.identified]", "[axes.pitch.identified]\nK_x = 1.0"), "unknown parameter"),
    (lambda t: t + "\n[[[", "not valid TOML"),
])
def test_bad_config_names_file_and_field(tmp_path, edit, message):
    from codegen.config import DEFAULT_CONFIG
    path = tmp_path / "bench.toml"
    path.write_text(edit(DEFAULT_CONFIG.read_text()))
    with pytest.raises(ConfigError, match=message) as err:
        load_config(path)
    assert "bench.toml" in str(err.value)


def test_missing_config_file():
    with pytest.raises(ConfigError, match="no such configuration"):
        load_config("/nonexistent/x.toml")


def test_from_control_keeps_the_names_of_the_system():
    dcm = control.ss([[-2.0, -1.0], [1.0, -0.5]], [[1.0, 0.0, 0.0, 0.0], [0.0, 0.3, 0.0, 0.0]],
                     [[1.0, 0.0], [0.0, 1.0]], [[0, 0, 1.0, 0], [0, 0, 0, 1.0]],
                     inputs=["v", "T_L", "f_i", "f_w"], outputs=["i_meas", "omega_meas"], states=["i", "omega"],
                     name="dcm")
    # roles by label, in any order
    m = FDIModel.from_control(dcm, controls=["v"], disturbances=["T_L"], faults=["f_w", "f_i"])
    assert m.name == "dcm" and [y.name for y in m.outputs] == ["i_meas", "omega_meas"]
    assert [x.name for x in m.states] == ["i", "omega"] and m.fault_names == ["f_w", "f_i"]
    assert m.Gf == sp.Matrix([[0, 1], [1, 0]])                 # f_w reaches omega_meas, f_i reaches i_meas
    assert sp.cancel(m.Gd[0] - sp.Rational(-3, 10) / ((s + 2) * (s + sp.Rational(1, 2)) + 1)) == 0
    # names given here win
    assert FDIModel.from_control(dcm, controls=["v"], disturbances=["T_L"], faults=["f_i", "f_w"],
                                 name="motor", outputs=["i", "w"]).name == "motor"
    with pytest.raises(ModelError, match=r"inputs without a role: \['T_L'\]"):
        FDIModel.from_control(dcm, controls=["v"], faults=["f_i", "f_w", "x"])
    tf = control.tf([[[1.0], [2.0]]], [[[1.0, 1.0], [1.0, 2.0]]], inputs=["f", "u"], outputs=["y_meas"], name="g")
    m2 = FDIModel.from_control(tf, controls=["u"], faults=["f"])
    assert (m2.name, [y.name for y in m2.outputs]) == ("g", ["y_meas"])
    assert sp.cancel(m2.Gu[0] - 2 / (s + 2)) == 0 and sp.cancel(m2.Gf[0] - 1 / (s + 1)) == 0


def test_from_control_with_default_names_keeps_the_positional_order():
    m = FDIModel.from_control(control.ss([[-1.0]], [[1.0, 2.0]], [[1.0]], [[0, 1.0]]), controls=["u"], faults=["f"])
    assert (m.name, [y.name for y in m.outputs], [x.name for x in m.states]) == ("model", ["y1"], ["x1"])
    assert sp.cancel(m.Gf[0] - (1 + 2 / (s + 1))) == 0


def test_a_residual_filter_exports_to_python_control_with_its_names():
    import numpy as np

    from codegen.fdi.model_file import load_model_file
    from pathlib import Path

    model = load_model_file(Path(__file__).resolve().parent.parent / "examples" / "models" / "mechanical.toml")
    bank = synthesize(model, [[0, 1, 1], [1, 0, 1], [1, 1, 0]])
    w = np.array([0.0, 0.7, 30.0, 400.0])
    subs = {p.symbol: p.value for p in model.parameters.values()}
    for f in bank:
        tf, ss = f.to_control("tf"), f.to_control("ss")
        assert tf.input_labels == ss.input_labels == list(model.filter_inputs)
        assert tf.output_labels == ss.output_labels == [f.name] and tf.name == f.name and ss.nstates == f.order
        want = np.array([[complex(e.subs(subs).subs(f.s, 1j * x)) for e in f.Q] for x in w])
        for sys_ in (tf, ss):
            got = np.array([sys_(1j * x)[0] for x in w])
            assert np.allclose(got, want, rtol=1e-9, atol=1e-12 * np.abs(want).max())
        rf = f.to_control("ss", internal=True)
        assert rf.input_labels == model.fault_names
        want_f = np.array([[complex(e.subs(subs).subs(f.s, 1j * x)) for e in f.Rf] for x in w])
        assert np.allclose(np.array([rf(1j * x)[0] for x in w]), want_f, rtol=1e-9, atol=1e-12)
    whole = bank.to_control("ss")
    assert whole.output_labels == [f.name for f in bank] and whole.input_labels == list(bank.inputs)
    assert whole.nstates == bank.order and whole.state_labels[0] == f"{bank[0].name}.x1"
    tf = bank.to_control("tf")
    assert np.allclose(tf(3j), whole(3j))
    with pytest.raises(ValueError, match="'tf' or 'ss'"):
        bank.to_control("zpk")
