"""generate-firmware end to end: the committed generated/fly_safe is what the
generator produces today (byte for byte), a failed run leaves the previous
output in place, and bad configurations get a clear error and exit 2."""
import re
import shutil
from pathlib import Path

import pytest

import tvcfdi.fly_safe_firmware as fw
import tvcfdi.backends as backends
from codegen.c.build import arm_toolchain
from codegen.c.output import MARKER

ROOT = Path(__file__).resolve().parent.parent
COMMITTED = ROOT / "generated" / "fly_safe"
CONFIG = ROOT / "configs" / "fly_safe.toml"


def tree(directory):
    """{relative path: bytes} of the generated files (build products excluded)."""
    return {str(p.relative_to(directory)): p.read_bytes() for p in sorted(directory.rglob("*"))
            if p.is_file() and "build" not in p.relative_to(directory).parts}


def previous_output(tmp_path):
    """An earlier generation's directory: its marker lists keep.txt as the tool's own."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("previous generation")
    (out / MARKER).write_text("# earlier run\nkeep.txt\n")
    return out


def tree_of_previous(out):
    return {k: v for k, v in tree(out).items() if k != MARKER}


@pytest.mark.skipif(arm_toolchain() is None, reason="the committed report carries Cortex-M7 sizes")
def test_regenerated_output_is_byte_identical_to_the_committed_one(tmp_path, capsys):
    out = previous_output(tmp_path)
    assert fw.main(["--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "equivalence: PASS" in printed and "Cortex-M7 object: text" in printed
    new = tree(out)
    assert "keep.txt" not in new  # the earlier generation's own entries were replaced
    old = tree(COMMITTED)
    stale = sorted(n for n in set(new) | set(old) if new.get(n) != old.get(n))
    assert not stale, (f"generated/fly_safe is stale in {stale}: the configuration, synthesis, simulator or "
                       "templates changed; run `generate-firmware` and commit generated/fly_safe")
    assert (out / "build" / "libfdi_fly_safe.so").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no temporary left


def test_a_failed_build_leaves_the_previous_output(tmp_path, monkeypatch, capsys):
    out = previous_output(tmp_path)
    real = backends.render

    def broken(*args, **kwargs):
        files = real(*args, **kwargs)
        files["fdi_fly_safe.c"] += "\nthis is not C;\n"
        return files

    monkeypatch.setattr(backends, "render", broken)
    assert fw.main(["--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "host build failed" in err and "previous output left in place" in err
    assert tree_of_previous(out) == {"keep.txt": b"previous generation"}
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_a_failed_equivalence_leaves_the_previous_output(tmp_path, monkeypatch):
    """If the C and the reference disagree, nothing is written."""
    out = previous_output(tmp_path)
    real = backends.compare

    def disagree(*args, **kwargs):
        res = real(*args, **kwargs)
        res.status_equal = False
        return res

    monkeypatch.setattr(backends, "compare", disagree)
    with pytest.raises(fw.FirmwareError, match="differ"):
        fw.generate_fly_safe(out=out, cases=[("short sine", "sine", None)], log=lambda m: None)
    assert tree_of_previous(out) == {"keep.txt": b"previous generation"}


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace("sample_rate_hz = 1000.0", "sample_rate_hz = -1.0"), "sample_rate_hz"),
    (lambda t: t[:t.index("[fdi]")], "missing table \\[fdi\\]"),
    (lambda t: re.sub(r"(\[fdi\.residuals\.r2_MA\]\n(?:#.*\n)*)threshold = \S+", r'\1threshold = "small"', t),
     "r2_MA.threshold"),
    (lambda t: t.replace("theta = [-200.0, 200.0]", ""), "no validity range for \\['theta'\\]"),
    (lambda t: "not toml = = =", "not valid TOML"),
])
def test_bad_config_exits_2_with_a_clear_message(tmp_path, capsys, edit, message):
    out = previous_output(tmp_path)
    bad = tmp_path / "bad.toml"
    bad.write_text(edit(CONFIG.read_text()))
    assert fw.main(["--config", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("generate-firmware: configuration error:")
    assert pytest.importorskip("re").search(message, err), err
    assert tree_of_previous(out) == {"keep.txt": b"previous generation"}


def test_missing_config_file(tmp_path, capsys):
    assert fw.main(["--config", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "no such configuration file" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_console_script_is_declared():
    text = (ROOT / "pyproject.toml").read_text()
    assert 'generate-firmware = "tvcfdi.fly_safe_firmware:main"' in text
    assert shutil.which("gcc")
