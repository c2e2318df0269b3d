"""Fuzzing the output marker's parser (codegen.c.output.owned_entries):
whatever a marker holds, a regeneration replaces only direct children of
its output directory, or refuses (OutputError) and touches nothing."""
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from codegen.c.output import MARKER, OutputError, owned_entries, staged_output

_PIECES = st.sampled_from(["..", ".", "/", "a", "b.c", "build", "\\", "\0", "#", " ", "~", "x" * 300,
                           "victim", "../victim", "/tmp", "\u00e9", "\n", "\r"])
_LINES = st.lists(st.one_of(st.text(max_size=40), st.lists(_PIECES, max_size=6).map("".join)), max_size=12)


def _tree(root):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(lines=_LINES)
def test_any_marker_is_refused_or_names_only_direct_children(tmp_path_factory, lines):
    root = tmp_path_factory.mktemp("m")
    out, victim = root / "out", root / "victim"
    victim.mkdir()
    (victim / "keep").write_text("keep")
    with staged_output(out) as tmp:
        (tmp / "a.c").write_text("1")
    (out / MARKER).write_text("\n".join(lines) + "\n", errors="surrogatepass")
    outside = _tree(root / "victim")
    try:
        names = owned_entries(out)
    except OutputError:
        names = None
    if names is not None:
        for name in names:
            assert (out / name).parent == out and name not in ("", ".", "..")
            assert Path(name).name == name
    try:
        with staged_output(out) as tmp:
            (tmp / "b.c").write_text("2")
    except OutputError:
        pass
    assert _tree(root / "victim") == outside and (victim / "keep").read_text() == "keep"
