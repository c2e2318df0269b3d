"""The comments of the generated C are only comments (codegen.c.object_code).

The generated files carry long comments a reviewer reads: the symbolic source
of every coefficient row (sympy text), the kernels' equations. Compiled with
every comment removed and the layout normalised, each committed C file gives
the same object, byte for byte, for the host and the Cortex-M7: no comment
holds code or hides any. The comparison itself is shown to see a one-digit
change. (Before/after a change of the generator: benchmarks/object_identity.py.)
"""
import shutil
from pathlib import Path

import pytest

from codegen.c.object_code import compare_sources, compile_object, differing_sections, sections, without_comments

ROOT = Path(__file__).resolve().parent.parent
FILES = ["generated/fly_safe/fdi_fly_safe.c", "generated/fly_safe/fdi_fly_safe_update.c",
         "generated/fly_safe_q31/fdi_fly_safe_q31.c"]
PROBE = """#include <stdint.h>
/* a table */
static const float gain[3] = { 0.5f, 0.25f, 2.0f };
float probe_step(float x, uint32_t k);
float probe_step(float x, uint32_t k)
{
    return gain[k % 3u] * x;   /* the product */
}
"""


def _targets():
    return [t for t, cc in (("host", "gcc"), ("m7", "arm-none-eabi-gcc")) if shutil.which(cc)]


def test_the_comparison_sees_a_changed_constant_and_not_a_comment(tmp_path):
    assert _targets() == ["host", "m7"]                       # CI installs both (.ci/run)
    for target in _targets():
        d = tmp_path / target
        for name, text in (("same", without_comments(PROBE)), ("digit", PROBE.replace("0.25f", "0.26f")),
                           ("code", PROBE.replace("* x;", "* x + 1.0f;"))):
            (d / name).mkdir(parents=True)
            (d / name / "probe.c").write_text(text)
        (d / "orig").mkdir()
        (d / "orig" / "probe.c").write_text(PROBE)
        orig = compile_object(d / "orig" / "probe.c", target, d / "orig" / "probe.o")
        same = compile_object(d / "same" / "probe.c", target, d / "same" / "probe.o")
        assert orig.read_bytes() == same.read_bytes()
        digit = compile_object(d / "digit" / "probe.c", target, d / "digit" / "probe.o")
        assert any(n.startswith(".rodata") for n in differing_sections(orig, digit))
        code = compile_object(d / "code" / "probe.c", target, d / "code" / "probe.o")
        assert any(n.startswith(".text") for n in differing_sections(orig, code))
        assert any(n.startswith(".text") and body for n, body in sections(orig).items())


@pytest.mark.parametrize("path", FILES)
def test_the_generated_c_compiles_to_the_same_object_without_its_comments(path, tmp_path):
    src = ROOT / path
    bare = tmp_path / "bare"
    bare.mkdir()
    for f in src.parent.iterdir():              # the file and its headers, every comment removed
        if f.suffix in (".c", ".h"):
            (bare / f.name).write_text(without_comments(f.read_text()))
    assert "/*" not in (bare / src.name).read_text()
    assert (bare / src.name).read_text().count("\n") < src.read_text().count("\n")
    rows = compare_sources(src, bare / src.name, tmp_path / "obj", targets=_targets())
    assert [t for t, _, _ in rows] == ["host", "m7"]
    assert [(t, where) for t, same, where in rows if not same] == []
