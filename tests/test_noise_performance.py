"""Noise inputs w (y += Gw w) and the performance analysis: fault
sensitivity (H- index), noise gain (H-inf) and the fault-to-noise gap."""
import numpy as np
import pytest
import sympy as sp

from codegen import FDIModel, synthesize
from codegen.fdi.analysis import performance
from tvcfdi.main import main
from codegen.fdi.model import ModelError
from codegen.fdi.model_file import parse_model

s = sp.Symbol("s")


def grid_peak(expr, lo=-4, hi=4, n=40001):
    """Brute-force sup_w |expr(iw)| on a dense log grid (the independent check)."""
    f = sp.lambdify(s, expr, "numpy")
    w = np.concatenate([[0.0], np.logspace(lo, hi, n)])
    return float(np.max(np.abs(np.asarray(f(1j * w), dtype=complex) * np.ones_like(w))))


def tf_model():
    Gw = sp.Matrix([[1 / (s + 2), s / (s**2 + sp.Rational(1, 5) * s + 1)]])
    return FDIModel.from_tf(sp.Matrix([1 / (s + 1)]), None, sp.Matrix([[1]]), s, Gw=Gw,
                            noise=["w_lag", "w_res"])


def test_gap_of_a_hand_example():
    """r = y - u/(s+1): Rf = 1, Rw = [1/(s+2), s/(s^2+s/5+1)]: gains 1/2 and 5
    (the resonance at 1 rad/s), gamma = sqrt(1/5 + 25) at w = 1."""
    bank = synthesize(tf_model(), [[1]])
    (p,) = performance(bank)
    assert p.beta == pytest.approx(1)
    assert p.noise_gains == pytest.approx({"w_lag": 0.5, "w_res": 5.0})
    assert p.gamma == pytest.approx(np.sqrt(0.2 + 25))
    assert p.gap == pytest.approx(1 / np.sqrt(25.2))
    assert p.scond == pytest.approx(1)


def test_state_space_noise_and_norms_against_a_grid():
    """Bw/Dw on a 3-state plant; every norm equals a dense-grid peak."""
    A = [[-1, 0, 0], [1, -2, 0], [0, 1, -3]]
    m = FDIModel.from_ss(A, [[1], [0], [0]], None, [[1, 0], [0, 0], [0, 0]],
                         [[1, 0, 0], [0, 1, 0], [0, 0, 1]], Df=[[0, 0], [0, 1], [0, 0]],
                         Bw=[[0], [1], [1]], Dw=[[0], [0], [sp.Rational(1, 10)]], noise=["w"])
    Gw = (sp.Matrix([[1, 0, 0], [0, 1, 0], [0, 0, 1]]) * (s * sp.eye(3) - sp.Matrix(A)).inv()
          * sp.Matrix([0, 1, 1]) + sp.Matrix([0, 0, sp.Rational(1, 10)]))
    assert all(sp.cancel(a - b) == 0 for a, b in zip(m.Gw, Gw))
    bank = synthesize(m, [[1, 0], [0, 1], [1, 1]])
    perf = performance(bank)
    assert sum(p.gamma > 0.01 for p in perf) >= 2
    for f, p in zip(bank, perf):
        Qy = f.Q[:, :m.p]
        assert sp.cancel((Qy * Gw)[0] - f.Rw[0]) == 0
        assert p.noise_gains["w"] == pytest.approx(grid_peak(f.Rw[0]), rel=1e-4)
        detected = [grid_peak(f.Rf[j]) for j, x in enumerate(f.spec) if x]
        assert p.beta == pytest.approx(min(detected), rel=1e-4)
        assert p.scond == pytest.approx(min(detected) / max(detected), rel=1e-4)
        assert p.gap == (pytest.approx(p.beta / p.gamma) if p.gamma else float("inf"))


def test_frequency_limited_fault_side():
    """freqs: beta is the least |Rf_j(iw)| over the frequencies given."""
    m = FDIModel.from_tf(sp.Matrix([1 / (s + 1)]), None, sp.Matrix([[1 / (s + 3)]]), s,
                         Gw=sp.Matrix([[1 / (s + 1)]]))
    bank = synthesize(m, [[1]])
    (p,) = performance(bank, freqs=[0, 4])
    rf = sp.lambdify(s, bank[0].Rf[0])
    assert p.beta == pytest.approx(min(abs(rf(0)), abs(rf(4j))))
    assert p.gamma == pytest.approx(grid_peak(bank[0].Rw[0]), rel=1e-4)  # whole axis


def test_no_noise_gap_is_infinite():
    m = FDIModel.from_tf(sp.Matrix([1 / (s + 1)]), None, sp.Matrix([[1]]), s)
    (p,) = performance(synthesize(m, [[1]]))
    assert m.mw == 0 and p.gamma == 0 and p.gap == float("inf")


def test_bad_noise_inputs():
    with pytest.raises(ModelError, match="Bw: shape 1x1, expected 2x1"):
        FDIModel.from_ss([[-1, 0], [0, -2]], None, None, [[1], [0]], [[1, 0]], Bw=[[1]], Dw=[[0]])
    with pytest.raises(ModelError, match="Gw.*not proper"):
        FDIModel.from_tf(None, None, sp.Matrix([[1]]), s, Gw=sp.Matrix([[s]]))
    with pytest.raises(ModelError, match="used twice"):
        FDIModel.from_tf(None, None, sp.Matrix([[1]]), s, Gw=sp.Matrix([[1]]), noise=["f1"])


NOISY = {
    "model": {"name": "noisy"},
    "parameters": {"a": 2},
    "states": {"x": {"derivative": "-a*x + u + f_act + w_load"}},
    "controls": {"u": {}},
    "faults": {"f_act": {}, "f_sens": {}},
    "noise": {"w_load": {"unit": "N"}, "w_meas": {}},
    "outputs": {"y1": {"equation": "x + f_sens + w_meas/10"}, "y2": {"equation": "x"}},
}


def test_model_file_noise_table_state_space_and_tf():
    m = parse_model(NOISY, "noisy.toml")
    assert m.noise_names == ["w_load", "w_meas"] and m.noise[0].unit == "N"
    a = next(sym for sym in m.parameters if str(sym) == "a")
    assert sp.simplify(m.Gw[0, 0] - 1 / (s + a)) == 0 and m.Gw[0, 1] == sp.Rational(1, 10)
    tf = {"model": {"name": "noisy_tf"}, "controls": {"u": {}}, "faults": {"f": {}},
          "noise": {"w": {}}, "outputs": {"y": {"equation": "u/(s+1) + f + w/(s+3)"}}}
    mt = parse_model(tf, "tf.toml")
    assert sp.simplify(mt.Gw[0, 0] - 1 / (s + 3)) == 0 and mt.mf == 1
    bad = dict(NOISY, noise={"w_load": {"units": "N"}, "w_meas": {}})
    with pytest.raises(ModelError, match=r"noise.*units"):
        parse_model(bad, "bad.toml")


def test_cli_performance(tmp_path, capsys):
    path = tmp_path / "noisy.toml"
    path.write_text('''
[model]
name = "noisy"
[parameters]
a = 2
[states]
x = { derivative = "-a*x + u + f_act + w_load" }
[controls]
u = {}
[faults]
f_act = {}
f_sens = {}
[noise]
w_load = {}
[outputs]
y1 = { equation = "x + f_sens" }
y2 = { equation = "x" }
''')
    assert main(["analyze", str(path), "--performance", "--spec", "[[0, 1]]"]) == 0
    out = capsys.readouterr().out
    assert "gap" in out and "r_f_sens" in out
    assert main(["analyze", str(path), "--performance", "--json"]) == 0
    import json
    data = json.loads(capsys.readouterr().out)
    assert data["noise"] == ["w_load"] and data["performance"]
    # y1 - y2 = f_sens: the load noise is decoupled with it, gap infinite (null in JSON)
    sens = [p for p in data["performance"] if p["spec"] == [0, 1]]
    assert sens and sens[0]["gap"] is None
    assert main(["synthesize", str(path), "--json", "--spec", "[[1, 0]]"]) == 0
    (bank,) = json.loads(capsys.readouterr().out).values()
    assert bank["filters"][0]["Rw"] and bank["filters"][0]["Rw"] != ["0"]
    assert "2 noise inputs" in repr(parse_model(NOISY, "noisy.toml"))
    code = main(["analyze", str(path), "--spec", "[[0, 1]]"])
    err = capsys.readouterr().err
    assert code == 2 and "needs --performance" in err
