"""The one atomic write (codegen.config.files) and the twin's copy: whole or
not at all, the old file kept on failure, no temporary left, a secret's mode."""
import stat

import pytest

from codegen.config.files import write_atomic
from sim_harness.sim import files as twin_files


@pytest.mark.parametrize("content, expected", [(b"new\x00", b"new\x00"), ("neu \u00fc\n", "neu \u00fc\n".encode())])
def test_bytes_and_text_replace_the_file_whole(tmp_path, content, expected):
    path = tmp_path / "f.txt"
    path.write_text("old")
    assert write_atomic(path, content) == path
    assert path.read_bytes() == expected and [p.name for p in tmp_path.iterdir()] == ["f.txt"]


@pytest.mark.parametrize("write", [write_atomic, twin_files.write_atomic])
def test_a_refused_or_failed_write_keeps_the_old_file(tmp_path, write):
    path = tmp_path / "params.toml"
    path.write_text("old")

    def half_then_fail(tmp):
        tmp.write_text("half")
        raise ValueError("refused by its check")

    with pytest.raises(ValueError, match="refused"):
        write(path, half_then_fail)
    assert path.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["params.toml"]


def test_a_secret_is_created_private(tmp_path):
    path = write_atomic(tmp_path / "key.h", "secret", mode=0o600)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600 and path.read_text() == "secret"


def test_the_twins_copy_keeps_the_suffix_its_writer_dispatches_on(tmp_path):
    seen = []
    twin_files.write_atomic(tmp_path / "run.parquet", lambda tmp: (seen.append(tmp.suffix), tmp.write_text("x")))
    assert seen == [".parquet"] and (tmp_path / "run.parquet").read_text() == "x"
