"""Property tests over the command lines' input parsers (issue 15): for any
input, either a clean value or an error that names the option, never an
unexpected exception."""
import json
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tvcfdi.main import _spec_rows
from codegen.config import ConfigError, finite_number
from tvcfdi.identification.command import _parse_fix
from tvcfdi.simulate import parse_assignments
from sim_harness.sim.errors import InputFileError, ProfileError
from sim_harness.sim.profiles import MAX_TICKS, tick_grid

JSON = st.recursive(st.none() | st.booleans() | st.integers(-3, 3) | st.floats(allow_nan=False) | st.text(max_size=3),
                    lambda inner: st.lists(inner, max_size=4), max_leaves=12)
NUMBERS = st.one_of(st.floats(), st.integers(-10**400, 10**400), st.booleans(), st.none(), st.text(max_size=4))


@settings(max_examples=300, deadline=None)
@given(st.one_of(JSON.map(json.dumps), st.text(max_size=30)), st.integers(1, 4))
def test_spec_parser_gives_0_1_rows_or_a_spec_error(text, mf):
    try:
        rows = _spec_rows(text, mf)
    except ValueError as exc:
        assert str(exc).startswith("--spec ")
        return
    assert rows and all(isinstance(r, list) and all(type(x) is int and x in (0, 1) for x in r) for r in rows)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.text(max_size=20), max_size=4))
def test_set_parser_gives_a_dict_or_names_the_item(items):
    try:
        out = parse_assignments(items, "--set")
    except InputFileError as exc:
        assert exc.path == "--set" and exc.field in items
        return
    assert isinstance(out, dict) and len(out) <= len(items)
    assert all(k and k == k.strip() for k in out)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.from_regex(r"[A-Za-z_]{1,4}=[-+0-9.eEinfa]{0,8}", fullmatch=True), max_size=3))
def test_fix_parser_gives_positive_finite_values_or_names_the_option(items):
    try:
        out = _parse_fix(items)
    except ValueError as exc:
        assert str(exc).startswith("--fix ")
        return
    assert all(math.isfinite(v) and v > 0 for v in out.values())


@settings(max_examples=300, deadline=None)
@given(NUMBERS, st.sampled_from([1e-3, 1e-4, 0.37]))
def test_duration_gives_a_tick_grid_or_names_the_duration(duration, Ts):
    try:
        t = tick_grid(duration, Ts)
    except ProfileError as exc:
        assert exc.field == "duration"
        return
    assert 1 <= t.size <= MAX_TICKS and np.isfinite(t).all() and t[0] == 0.0
    assert abs(t.size * Ts - float(duration)) <= Ts / 2 + 1e-9 * abs(float(duration))


@settings(max_examples=300, deadline=None)
@given(NUMBERS, st.booleans())
def test_number_check_gives_a_finite_float_or_names_the_key(value, positive):
    try:
        v = finite_number(value, "the.key", positive, (1e-12, 1e12))
    except ConfigError as exc:
        assert str(exc).startswith("the.key: ")
        return
    assert isinstance(v, float) and math.isfinite(v) and (v > 0 or not positive)
    assert v == 0 or 1e-12 <= abs(v) <= 1e12
