"""The text the generated C gives as each coefficient's source
(codegen.discrete.provenance) and the names of the Tustin constants in the
update program (codegen.discrete.coefficients.TustinConstant)."""
import pickle

import pytest
import sympy as sp

from codegen.discrete.coefficients import TustinConstant, _Builder
from codegen.discrete.provenance import check_comment, parameter_lines, polynomial_text

L_g, L_a, J_e, K_p, R_m, L_m, s = sp.symbols("L_g L_a J_e K_p R_m L_m s")


def test_polynomials_read_in_descending_powers_with_bracketed_coefficients():
    assert polynomial_text([1, (K_p + R_m) / L_m, 2]) == "s**2 + ((K_p + R_m)/L_m)*s + 2"
    assert polynomial_text([-L_a / J_e, -L_g]) == "-(L_a/J_e)*s - L_g"
    assert polynomial_text([0, 0, -L_g]) == "-L_g"           # leading zeros dropped
    assert polynomial_text([L_g, 0, 1]) == "L_g*s**2 + 1"      # a single name needs no brackets
    assert polynomial_text([0]) == "0"
    # the same coefficients always give the same text (sympy's canonical str)
    assert polynomial_text([1, (R_m + K_p) / L_m]) == polynomial_text([1, (K_p + R_m) / L_m])
    # a numeric (approximate) row: floats to 6 significant digits
    assert polynomial_text([sp.Float(0.123456789), sp.Float(-2.5)]) == "0.123457*s - 2.50000"


def test_a_comment_cannot_hold_a_comment_delimiter():
    assert check_comment("= -L_g") == "= -L_g"
    for bad in ("a */ b", "/* x", "what??/"):
        with pytest.raises(ValueError):
            check_comment(bad)


def test_parameter_lines_wrap_and_name_units():
    from codegen.discrete.provenance import FilterSource
    src = FilterSource(("1",), "1", parameters=(("L_g", 0.0021, "m/rad"), ("eta", 0.9, "-"), ("x", None, "")))
    assert parameter_lines([src, None], width=30) == ["L_g = 0.0021 m/rad, eta = 0.9,", "x = unset"]


def test_tustin_constants_keep_their_value_and_name_what_is_folded_from_them():
    K = TustinConstant(2000.0, "K")
    K2 = TustinConstant(4e6, "K^2")
    assert K == 2000.0 and hash(K) == hash(2000.0) and repr(K) == "2000.0" and K.hex() == (2000.0).hex()
    back = pickle.loads(pickle.dumps(K2))
    assert back == 4e6 and back.symbol == "K^2"
    b = _Builder()
    assert b.op("*", 1.0, K2).symbol == "K^2"                 # the monic leading coefficient times K^2
    folded = b.op("neg", b.op("*", b.op("*", 1.0, K2), 2.0))
    assert folded == -8e6 and folded.symbol == "-2 K^2"
    assert not hasattr(b.op("*", 3.0, 2.0), "symbol")        # constants not from K stay plain
    t = b.op("*", "t0", K)                                    # an emitted operation keeps the named operand
    assert b.ops[-1] == (t, "*", "t0", 2000.0) and b.ops[-1][3].symbol == "K"
