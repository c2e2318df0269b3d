"""Text from users is read by one checked grammar (codegen.fdi.expressions):
it never runs code, and its size, nesting and degree are bounded before any
algebra (hardening issue, items 3, 4 and the model-text cases of 17)."""
from __future__ import annotations

import ast
import json
import textwrap
from pathlib import Path

import pytest
import sympy as sp

from codegen import FDIModel, ModelError, load_model_file
from codegen.fdi.expressions import MAX_DEGREE, ExpressionError, parse_expression
from tvcfdi import main as cli

ROOT = Path(__file__).resolve().parent.parent
INJECTION = '__import__("os").system("touch {witness}")'


def _model(tmp_path, equation, parameters="", name="m.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent('''
        [model]
        name = "m"
        [parameters]
        {parameters}
        [controls]
        u = {{}}
        [faults]
        f1 = {{}}
        [outputs.y]
        equation = "{equation}"
        ''').format(parameters=parameters, equation=equation))
    return path


def test_reference_runs_no_code(tmp_path, capsys):
    """The reported attack: ``--reference`` went through sympy.sympify (eval)."""
    witness = tmp_path / "witness"
    model = _model(tmp_path, "u/(s+1) + f1")
    ref = json.dumps([[INJECTION.format(witness=witness), 0]])
    code = cli.main(["synthesize", str(model), "--reference", ref])
    assert code == 2 and not witness.exists()
    err = capsys.readouterr().err
    assert "--reference row 0 entry 0" in err and "not allowed" in err and "Traceback" not in err


def test_reference_still_reads_expressions_in_s_and_the_parameters(tmp_path, capsys):
    model = _model(tmp_path, "u/(s+a) + f1", "a = { value = 2 }")
    assert cli.main(["synthesize", str(model), "--reference", '[["a/(s+a)"]]']) == 0
    assert cli.main(["synthesize", str(model), "--reference", '[["b/(s+1)"]]']) == 2
    assert "unknown name 'b'" in capsys.readouterr().err


@pytest.mark.parametrize("text", [INJECTION.format(witness="/tmp/x"), "a.__class__", "[1][0]", "'s'",
                                  "lambda: 1", "a if a else a", "a < 1"])
def test_the_grammar_refuses_anything_but_arithmetic(text):
    with pytest.raises(ExpressionError, match="not allowed|cannot parse"):
        parse_expression(text, {"a": sp.Symbol("a")}, "here")


def test_model_constructors_never_eval_strings(tmp_path):
    witness = tmp_path / "witness"
    bad = INJECTION.format(witness=witness)
    with pytest.raises(ModelError, match="not allowed"):
        FDIModel.from_ss([[-1]], [[1]], None, [[1]], [[1]], parameters={"k": bad})
    with pytest.raises(ModelError, match="not allowed"):
        FDIModel.from_ss([[bad]], [[1]], None, [[1]], [[1]])
    with pytest.raises(ModelError, match="not allowed"):
        FDIModel.from_tf([[bad]], None, [[1]], sp.Symbol("s"))
    assert not witness.exists()
    m = FDIModel.from_ss([["-k"]], [[1]], None, [[1]], [[1]], parameters={"k": "3/2"})
    assert m.parameters[sp.Symbol("k")].value == sp.Rational(3, 2)


@pytest.mark.parametrize("equation, why", [
    ("u/((s+1)^64)^64 + f1", "combined degree 4097"),      # grew to 7.2 GB before
    ("u/((s+1)^9)^9 + f1", "combined degree 82"),          # order 81 was accepted
    ("u/(s+1)^81 + f1", "exceeds the limit"),
    ("-" * 100_000 + "u + f1", "characters exceeds"),      # RecursionError before
    (" + ".join(["u"] * 200_000) + " + f1", "characters exceeds"),   # MemoryError before
    ("(" * 150 + "u" + ")" * 150 + " + f1", "nested more than"),
])
def test_model_text_size_is_bounded_before_any_algebra(tmp_path, capsys, equation, why):
    path = _model(tmp_path, equation)
    with pytest.raises(ModelError, match=why):
        load_model_file(path)
    assert cli.main(["analyze", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "[outputs.y].equation" in err and "Traceback" not in err


def test_the_degree_limit_admits_what_it_says():
    s = sp.Symbol("s")
    assert parse_expression(f"1/(s+1)^{MAX_DEGREE - 1}", {"s": s}, "here") == 1 / (s + 1) ** (MAX_DEGREE - 1)
    with pytest.raises(ExpressionError, match="combined degree"):
        parse_expression(f"s/(s+1)^{MAX_DEGREE}", {"s": s}, "here")


def test_an_oversized_model_file_is_refused_unread(tmp_path):
    path = tmp_path / "big.toml"
    path.write_text("# " + "x" * (2 << 20))
    with pytest.raises(ModelError, match="larger than"):
        load_model_file(path)


def test_a_closed_form_that_divides_by_zero_at_the_values_is_named(tmp_path, capsys):
    """``L = 0`` in ``u/(s+L)``: the synthesised 1/L coefficient raised a bare
    TypeError (ZeroDivisionError before) in generate."""
    path = _model(tmp_path, "u/(s+L) + f1", "L = { value = 0 }")
    out = tmp_path / "out"
    assert cli.main(["generate", "--model", str(path), "--spec", "[[1]]", "--weak", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "divides by zero" in err and "L = 0" in err and "Traceback" not in err
    assert not out.exists()


def test_no_code_path_evaluates_text():
    """eval/exec, sympy's parse_expr and a non-strict sympify (eval of a
    string) appear nowhere but in the checked grammar."""
    found = []
    for pkg in ("codegen", "sim_harness", "tvcfdi"):
        for path in (ROOT / pkg).rglob("*.py"):
            if path == ROOT / "codegen" / "fdi" / "expressions.py":
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                if not isinstance(node, ast.Call):
                    continue
                name = node.func.attr if isinstance(node.func, ast.Attribute) else getattr(node.func, "id", "")
                strict = any(k.arg == "strict" and getattr(k.value, "value", False) for k in node.keywords)
                if name in ("eval", "exec", "parse_expr") and not isinstance(node.func, ast.Attribute) \
                        or name == "parse_expr" or name == "sympify" and not strict:
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno} {name}")
    assert found == []
