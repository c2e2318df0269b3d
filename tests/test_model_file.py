"""The TOML model format (codegen.fdi.model_file, docs/model-format.md)."""
from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest
import sympy as sp

import codegen
from codegen import ModelError
from codegen.apps.fly_safe import FLY_SAFE_SPECS, builtin_model, power_stage
from codegen.config import load_config
from codegen.fdi.model_file import load_model_file, parse_model

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples" / "models"
s = sp.Symbol("s")

MOTOR = """
[model]
name = "dc_motor_speed"
description = "motor speed loop"

[parameters]
J = { value = 2.0e-5, unit = "kg m^2", description = "rotor inertia" }
b = 0.1
k_t = { value = 0.03, unit = "N m/A" }

[states]
omega = { unit = "rad/s", description = "shaft speed", derivative = "(k_t*(u + f_act) - b*omega + d)/J" }

[controls]
u = { unit = "A", description = "current demand" }

[disturbances]
d = { unit = "N m" }

[faults]
f_act = { unit = "A", description = "actuator fault" }
f_sens = { unit = "rad/s" }

[outputs]
omega_meas = { unit = "rad/s", equation = "omega + f_sens" }
"""

TF = """
[model]
name = "unstable"

[controls]
u = {}

[faults]
f1 = {}
f2 = {}

[outputs]
y1 = { equation = "u/(s - 1) + f1" }
y2 = { equation = "u/(s - 1) + f2" }
"""


def write(tmp_path, text, name="motor.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def sub(text, old, new):
    assert old in text, old
    return text.replace(old, new, 1)


MOTOR_EQ = 'equation = "omega + f_sens"'
MOTOR_DER = 'derivative = "(k_t*(u + f_act) - b*omega + d)/J"'
TF_EQ = 'equation = "u/(s - 1) + f1"'

# (id, base text, replacement (old, new) or None for a full text, expected field, expected words)
MALFORMED = [
    ("invalid-toml", "[model\nname = 1", None, "", "not valid TOML"),
    ("missing-model", sub(MOTOR, '[model]\nname = "dc_motor_speed"\ndescription = "motor speed loop"', ""),
     None, "", "missing [model]"),
    ("missing-outputs", MOTOR.split("[outputs]")[0], None, "", "missing [outputs]"),
    ("missing-faults", MOTOR, ("[faults]\nf_act = { unit = \"A\", description = \"actuator fault\" }\n"
                               "f_sens = { unit = \"rad/s\" }\n", ""), "", "missing [faults]"),
    ("missing-name", MOTOR, ('name = "dc_motor_speed"\n', ""), "[model].name", "missing"),
    ("bad-model-name", MOTOR, ('name = "dc_motor_speed"', 'name = "dc motor"'), "[model].name",
     "is not a name"),
    ("unknown-table", MOTOR, ("[outputs]", "[output]"), "", "unknown table [output] (did you mean 'outputs'?)"),
    ("unknown-field", MOTOR, (MOTOR_EQ, 'equaton = "omega + f_sens"'), "[outputs.omega_meas]",
     "unknown field 'equaton' (did you mean 'equation'?)"),
    ("unknown-name", MOTOR, (MOTOR_EQ, 'equation = "omeg + f_sens"'), "[outputs.omega_meas].equation",
     "unknown name 'omeg' (did you mean 'omega'?)"),
    ("unknown-name-derivative", MOTOR, (MOTOR_DER, 'derivative = "(k*u - b*omega + d)/J"'),
     "[states.omega].derivative", "unknown name 'k'"),
    ("output-in-equation", MOTOR, (MOTOR_EQ, 'equation = "omega_meas + f_sens"'),
     "[outputs.omega_meas].equation", "'omega_meas' is an output"),
    ("param-string", MOTOR, ("b = 0.1", 'b = "0.1"'), "[parameters].b", "is not a number"),
    ("param-bool", MOTOR, ("b = 0.1", "b = true"), "[parameters].b", "a boolean (True) is not a number"),
    ("param-nan", MOTOR, ("b = 0.1", "b = nan"), "[parameters].b", "not a finite number"),
    ("param-inf", MOTOR, ("value = 2.0e-5", "value = inf"), "[parameters.J].value", "not a finite number"),
    ("param-array", MOTOR, ("b = 0.1", "b = [0.1]"), "[parameters].b", "is not a number"),
    ("param-table-field", MOTOR, ('unit = "N m/A" }', 'units = "N m/A" }'), "[parameters.k_t]",
     "unknown field 'units'"),
    ("param-shadows-signal", MOTOR, ("b = 0.1", "b = 0.1\nd = 2.0"), "[parameters].d",
     "also declared in [disturbances]; a parameter may not shadow a signal name"),
    ("param-reserved-s", MOTOR, ("b = 0.1", "b = 0.1\ns = 2.0"), "[parameters].s", "reserved"),
    ("product-of-signals", MOTOR, (MOTOR_DER, 'derivative = "(k_t*u*omega - b*omega + d)/J"'),
     "[states.omega].derivative", "not linear"),
    ("product-of-inputs", MOTOR, (MOTOR_EQ, 'equation = "omega + f_sens*u"'),
     "[outputs.omega_meas].equation", "a product of two signals"),
    ("state-squared", MOTOR, (MOTOR_DER, 'derivative = "(k_t*u - b*omega^2 + d)/J"'),
     "[states.omega].derivative", "'omega' enters nonlinearly"),
    ("signal-in-denominator", MOTOR, (MOTOR_EQ, 'equation = "1/omega + f_sens"'),
     "[outputs.omega_meas].equation", "'omega' enters nonlinearly"),
    ("sin", MOTOR, (MOTOR_DER, 'derivative = "(k_t*u - b*sin(omega) + d)/J"'),
     "[states.omega].derivative", "function sin() is not allowed"),
    ("constant-term", MOTOR, (MOTOR_EQ, 'equation = "omega + f_sens + 1"'),
     "[outputs.omega_meas].equation", "constant term 1"),
    ("parameter-offset", MOTOR, (MOTOR_EQ, 'equation = "omega + f_sens + b"'),
     "[outputs.omega_meas].equation", "constant term b"),
    ("range-not-a-pair", MOTOR, ('u = { unit = "A", description = "current demand" }',
                                 'u = { unit = "A", range = [1.0] }'), "[controls.u].range", "expected [lo, hi]"),
    ("range-empty", MOTOR, ('d = { unit = "N m" }', 'd = { unit = "N m", range = [1.0, -1.0] }'),
     "[disturbances.d].range", "expected lo < hi"),
    ("range-string", MOTOR, (MOTOR_EQ, MOTOR_EQ + ', range = ["-1", 1]'), "[outputs.omega_meas].range[0]",
     "is not a number"),
    ("range-inf", MOTOR, (MOTOR_EQ, MOTOR_EQ + ', range = [-inf, 1]'), "[outputs.omega_meas].range[0]",
     "not a finite number"),
    ("range-on-a-fault", MOTOR, ('f_sens = { unit = "rad/s" }', 'f_sens = { unit = "rad/s", range = [0, 1] }'),
     "[faults.f_sens]", "unknown field 'range'"),
    ("fractional-exponent", MOTOR, (MOTOR_DER, 'derivative = "(k_t*u - b*omega + d)/J^0.5"'),
     "[states.omega].derivative", "must be an integer"),
    ("code-injection", MOTOR, (MOTOR_EQ, "equation = \"__import__('os').system('true')\""),
     "[outputs.omega_meas].equation", "is not allowed"),
    ("attribute", MOTOR, (MOTOR_EQ, 'equation = "omega.real + f_sens"'),
     "[outputs.omega_meas].equation", "is not allowed"),
    ("string-literal", MOTOR, (MOTOR_EQ, "equation = \"omega + 'f_sens'\""),
     "[outputs.omega_meas].equation", "is not allowed"),
    ("syntax", MOTOR, (MOTOR_EQ, 'equation = "omega +"'), "[outputs.omega_meas].equation", "cannot parse"),
    ("implicit-product", MOTOR, (MOTOR_EQ, 'equation = "2 omega + f_sens"'),
     "[outputs.omega_meas].equation", "cannot parse"),
    ("empty-equation", MOTOR, (MOTOR_EQ, 'equation = ""'), "[outputs.omega_meas].equation", "empty expression"),
    ("blank-derivative", MOTOR, (MOTOR_DER, 'derivative = "   "'), "[states.omega].derivative",
     "empty expression"),
    ("number-equation", MOTOR, (MOTOR_EQ, "equation = 0"), "[outputs.omega_meas].equation",
     "expected a string expression"),
    ("missing-equation", MOTOR, (", " + MOTOR_EQ, ""), "[outputs.omega_meas].equation", "missing"),
    ("missing-derivative", MOTOR, (", " + MOTOR_DER, ""), "[states.omega].derivative", "missing"),
    ("empty-states", MOTOR, ("omega = { unit = \"rad/s\", description = \"shaft speed\", " + MOTOR_DER + " }", ""),
     "[states]", "empty"),
    ("ss-output-uses-s", MOTOR, (MOTOR_EQ, 'equation = "s*omega + f_sens"'),
     "[outputs.omega_meas].equation", "'s' is the Laplace variable"),
    ("ss-derivative-uses-s", MOTOR, (MOTOR_DER, 'derivative = "s*omega"'),
     "[states.omega].derivative", "only in a transfer-function model"),
    ("duplicate-roles", MOTOR, ('f_sens = { unit = "rad/s" }', 'f_sens = { unit = "rad/s" }\nu = {}'),
     "[faults.u]", "'u' is already declared in [controls]"),
    ("state-input-clash", MOTOR, ('d = { unit = "N m" }', 'omega = { unit = "N m" }'),
     "[disturbances.omega]", "already declared in [states]"),
    ("signal-not-a-table", MOTOR, ('u = { unit = "A", description = "current demand" }', 'u = "A"'),
     "[controls.u]", "expected a table"),
    ("keyword-name", MOTOR, ('d = { unit = "N m" }', 'lambda = { unit = "N m" }'),
     "[disturbances.lambda]", "not a usable name"),
    ("unit-not-string", MOTOR, ('d = { unit = "N m" }', "d = { unit = 3 }"), "[disturbances.d].unit",
     "expected a string"),
    ("unused-fault", MOTOR, (MOTOR_EQ, 'equation = "omega"'), "[faults.f_sens]",
     "enters no derivative or output equation"),
    ("source-tf-without-source", MOTOR, (MOTOR_EQ, MOTOR_EQ + ', source_tf = "1/(s + 1)"'),
     "[outputs.omega_meas].source_tf", "without 'source'"),
    ("source-tf-improper", MOTOR, (MOTOR_EQ, MOTOR_EQ + ', source = "enc", source_tf = "s"'),
     "[outputs.omega_meas].source_tf", "improper in s"),
    ("source-tf-signal", MOTOR, (MOTOR_EQ, MOTOR_EQ + ', source = "enc", source_tf = "omega/(s+1)"'),
     "[outputs.omega_meas].source_tf", "'omega' is a signal"),
    ("tf-improper-noise", sub(TF, "[faults]", "[noise]\nw1 = {}\n\n[faults]"),
     (TF_EQ, 'equation = "u/(s - 1) + f1 + s*w1"'),
     "[outputs.y1].equation", "the transfer function from noise input 'w1', s, is improper in s"),
    ("both-derivative-and-algebraic", MOTOR, (MOTOR_DER, MOTOR_DER + ', algebraic = "omega"'),
     "[states.omega]", "both 'derivative' and 'algebraic'"),
    ("tf-nonlinear", TF, (TF_EQ, 'equation = "u*f1/(s - 1) + f1"'), "[outputs.y1].equation", "not linear"),
    ("tf-division-by-zero", TF, (TF_EQ, 'equation = "u/(s - s) + f1"'), "[outputs.y1].equation",
     "divides by zero"),
    ("tf-unknown", TF, (TF_EQ, 'equation = "k/(s - 1)*u + f1"'), "[outputs.y1].equation",
     "unknown name 'k'"),
]


@pytest.mark.parametrize("base, change, field, words", [m[1:] for m in MALFORMED],
                         ids=[m[0] for m in MALFORMED])
def test_malformed_file_names_file_and_field(tmp_path, base, change, field, words):
    text = base if change is None else sub(base, *change)
    path = write(tmp_path, text)
    with pytest.raises(ModelError) as info:
        load_model_file(path)
    message = str(info.value)
    assert isinstance(info.value, ValueError)
    assert message.startswith(f"{path}{' ' + field if field else ''}:"), message
    assert words in message, message


def test_missing_file_is_a_model_error(tmp_path):
    with pytest.raises(ModelError, match="no such model file"):
        load_model_file(tmp_path / "nothing.toml")


def test_parse_model_prefixes_messages_with_where():
    data = tomllib.loads(sub(MOTOR, MOTOR_EQ, 'equation = "omeg + f_sens"'))
    with pytest.raises(ModelError, match=r"^motor\.toml \[outputs\.omega_meas\]\.equation: "
                                         r"unknown name 'omeg'"):
        parse_model(data, "motor.toml")


# ------------------------------------------------------------------ fields come through
def test_fields_come_through(tmp_path):
    model = load_model_file(write(tmp_path, MOTOR))
    assert model.name == "dc_motor_speed" and model.description == "motor speed loop"
    assert [x.name for x in model.states] == ["omega"]
    assert model.states[0].unit == "rad/s" and model.states[0].description == "shaft speed"
    assert [(c.name, c.unit, c.description) for c in model.controls] == [("u", "A", "current demand")]
    assert [(c.name, c.unit) for c in model.disturbances] == [("d", "N m")]
    assert [(f.name, f.unit, f.description) for f in model.faults] == [
        ("f_act", "A", "actuator fault"), ("f_sens", "rad/s", "")]
    assert [(y.name, y.unit, y.source, y.source_tf) for y in model.outputs] == [
        ("omega_meas", "rad/s", None, 1)]
    params = {str(k): v for k, v in model.parameters.items()}
    assert params["J"].value == sp.Rational(1, 50000) and params["J"].unit == "kg m^2"
    assert params["J"].description == "rotor inertia"
    assert params["b"].value == sp.Rational(1, 10) and params["b"].unit == "-"   # 0.1 is 1/10
    assert params["k_t"].value == sp.Rational(3, 100) and params["k_t"].description == ""
    assert all(isinstance(p.value, sp.Rational) for p in params.values())
    assert all(p.symbol.is_positive for p in params.values())
    J, b, k_t = (params[n].symbol for n in ("J", "b", "k_t"))
    A, B, C, D = model.ss
    assert A == sp.Matrix([[-b / J]])
    assert B == sp.Matrix([[k_t / J, 1 / J, k_t / J, 0]])   # columns [u d f_act f_sens]
    assert C == sp.Matrix([[1]]) and D == sp.Matrix([[0, 0, 0, 1]])


def test_ranges_come_through(tmp_path):
    text = sub(sub(MOTOR, 'u = { unit = "A", description = "current demand" }', 'u = { unit = "A", range = [-10, 10] }'),
               MOTOR_EQ, MOTOR_EQ + ", range = [-600.0, 6.0e2]")
    model = load_model_file(write(tmp_path, text))
    assert model.controls[0].range == (-10.0, 10.0) and model.outputs[0].range == (-600.0, 600.0)
    assert model.disturbances[0].range is None


def test_parameter_assumptions_and_missing_values(tmp_path):
    text = sub(MOTOR, "b = 0.1", "b = -0.25\nc = { unit = \"1/s\" }\nz = 0")
    text = sub(text, MOTOR_EQ, 'equation = "omega + (c + z)*f_sens"')
    params = {str(k): v for k, v in load_model_file(write(tmp_path, text)).parameters.items()}
    assert params["b"].value == sp.Rational(-1, 4) and params["b"].symbol.is_positive is None
    assert params["z"].value == 0 and params["z"].symbol.is_positive is None
    assert params["c"].value is None and params["c"].symbol.is_positive and params["c"].unit == "1/s"


def test_decimal_numbers_in_expressions_are_exact(tmp_path):
    text = sub(MOTOR, MOTOR_EQ, 'equation = "0.1*omega + 2.5e-3*f_sens"')
    A, B, C, D = load_model_file(write(tmp_path, text)).ss
    assert C[0, 0] == sp.Rational(1, 10) and D[0, 3] == sp.Rational(1, 400)


def test_order_of_signals_is_the_file_order(tmp_path):
    text = sub(TF, "f1 = {}\nf2 = {}", "f2 = {}\nf1 = {}")
    model = load_model_file(write(tmp_path, text))
    assert model.fault_names == ["f2", "f1"]
    assert model.Gf == sp.Matrix([[0, 1], [1, 0]])


# ------------------------------------------------------------------ round trips
def _fly_safe_pitch():
    return load_config().axes["pitch"]


def _values(model):
    return {sym: par.value for sym, par in model.parameters.items()}


def _same_filters(bank_a, bank_b, values):
    assert len(bank_a) == len(bank_b)
    for fa, fb in zip(bank_a, bank_b):
        assert fa.inputs == fb.inputs and fa.order == fb.order and fa.spec == fb.spec
        qa, qb = fa.Q.subs(values), fb.Q.subs(values)
        assert all(sp.simplify(a - b) == 0 for a, b in zip(qa, qb)), (fa.Q, fb.Q)
        assert all(sp.simplify(a - b) == 0 for a, b in zip(fa.Rf.subs(values), fb.Rf.subs(values)))


def test_power_stage_file_matches_builtin_model():
    values = _fly_safe_pitch()
    from_file = load_model_file(EXAMPLES / "power_stage.toml")
    builtin = power_stage(values, axis="pitch")
    assert from_file.name == builtin.name
    # the file's values are the configuration's, exactly
    assert from_file.symbols == builtin.symbols and from_file.values == builtin.values
    assert {str(k): float(v.value) for k, v in from_file.parameters.items()} == {
        k: values[k] for k in ("L_m", "R_m", "K_p", "K_i")}
    for a, b in (("states", "states"), ("outputs", "outputs"), ("controls", "controls"),
                 ("faults", "faults")):
        assert getattr(from_file, a) == getattr(builtin, b)
    assert [(p.unit, p.description) for p in map(from_file.parameters.get, from_file.symbols)] == [
        (p.unit, p.description) for p in map(builtin.parameters.get, builtin.symbols)]
    assert all((a - b).applyfunc(sp.simplify) == sp.zeros(*a.shape)
               for a, b in zip(from_file.ss, builtin.ss))
    spec = [[1, 0], [0, 1]]
    _same_filters(codegen.synthesize(from_file, spec), codegen.synthesize(builtin, spec),
                  _values(builtin))


def test_mechanical_file_matches_builtin_model():
    from_file = load_model_file(EXAMPLES / "mechanical.toml")
    builtin = builtin_model("mechanical", load_config(), "pitch")
    assert from_file.symbols == builtin.symbols and from_file.values == builtin.values
    assert from_file.outputs == builtin.outputs   # incl. source = theta and its source_tf
    assert all((a - b).applyfunc(sp.simplify) == sp.zeros(*a.shape)
               for a, b in zip(from_file.ss, builtin.ss))
    spec = FLY_SAFE_SPECS["mechanical"]
    _same_filters(codegen.synthesize(from_file, spec), codegen.synthesize(builtin, spec),
                  _values(builtin))


def test_transfer_function_model_loads_and_synthesises(tmp_path):
    model = load_model_file(write(tmp_path, TF))
    assert model.states == () and model.degree_bound == 1
    assert model.G == sp.Matrix([[1 / (s - 1), 1, 0], [1 / (s - 1), 0, 1]])
    bank = codegen.synthesize(model, [[1, 0], [0, 1]])
    for k, f in enumerate(bank):
        assert [bool(sp.simplify(r) != 0) for r in f.Rf] == [k == 0, k == 1]
        den = sp.Poly(f.denominator, s)
        assert all(sp.re(root) < 0 for root in sp.roots(den))   # stable filter for an unstable plant


def test_transfer_function_example_with_parameter():
    model = load_model_file(EXAMPLES / "unstable_tf.toml")
    a = sp.Symbol("a", positive=True)
    assert model.parameters[a].value == 1 and model.parameters[a].unit == "1/s"
    assert sp.simplify(model.Gu[0] - 1 / (s - a)) == 0
    bank = codegen.synthesize(model, [[1, 0], [0, 1]])
    assert [f.order for f in bank] == [1, 1]


def test_dc_motor_example_source_signal():
    model = load_model_file(EXAMPLES / "dc_motor_speed.toml")
    omega_f = model.outputs[-1]
    w_f = sp.Symbol("w_f", positive=True)
    assert omega_f.source == "theta" and omega_f.sensor == "theta"
    assert sp.simplify(omega_f.source_tf - w_f * s / (s + w_f)) == 0
    # the encoder fault reaches omega_f through exactly the firmware filter
    assert sp.simplify(model.Gf[2, 2] - omega_f.source_tf) == 0
    bank = codegen.synthesize(model, [[0, 1, 1]], freqs=None)
    assert bank[0].order == 1


@pytest.mark.parametrize("path", sorted(EXAMPLES.glob("*.toml")), ids=lambda p: p.name)
def test_every_example_loads(path):
    model = load_model_file(path)
    assert model.mf >= 1 and model.p >= 1


def test_complete_example_in_the_docs_loads(tmp_path):
    doc = (ROOT / "docs" / "model-format.md").read_text()
    section = doc.split("## Complete example", 1)[1]
    block = re.search(r"```toml\n(.*?)```", section, re.S).group(1)
    model = load_model_file(write(tmp_path, block, "doc_example.toml"))
    assert model.mf >= 1
    # the transfer-function variant the docs state is the same plant
    variant = re.search(r'`(equation = "[^`]*")`', section.split("```", 2)[2]).group(1)
    data = tomllib.loads(block)
    del data["states"]
    data["outputs"]["omega_meas"]["equation"] = tomllib.loads(variant)["equation"]
    tf = parse_model(data, "doc_example_tf")
    assert (tf.G - model.G).applyfunc(sp.simplify) == sp.zeros(*model.G.shape)


def test_entries_as_sub_tables_read_like_inline_tables(tmp_path):
    text = sub(MOTOR, "[outputs]\nomega_meas = { unit = \"rad/s\", equation = \"omega + f_sens\" }",
               "[outputs.omega_meas]\nunit = \"rad/s\"\nequation = \"omega + f_sens\"")
    assert load_model_file(write(tmp_path, text)).ss == load_model_file(write(tmp_path, MOTOR, "b.toml")).ss


@pytest.mark.parametrize("data, words", [
    ([1, 2], "a model is a table of tables"),
    ({"model": "x"}, "'model' must be a table [model]"),
    ({"model": {"name": "m"}, "faults": {"f": {}}, "outputs": {"y": {"equation": "f"}},
      "parameters": [1]}, "'parameters' must be a table"),
])
def test_parse_model_rejects_wrong_shapes(data, words):
    with pytest.raises(ModelError, match=re.escape(words)):
        parse_model(data, "mem")
