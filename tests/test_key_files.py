"""Key files of the authenticated frames (issue 23 item 9, docs/frames.md
Authentication): a key readable by others is warned about, an all-zero or
short key and a key inside the repository are refused, the read is bounded
(a device or a huge file is not read whole), and ``auth new`` says what it
wrote without a warning."""
from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from sim_harness.verify.transports.auth import (KeyFileError, KeyFilePermissionWarning, load_key,
                                                new_key_file)

ROOT = Path(__file__).resolve().parent.parent


def _cli(*args, cwd=None):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "sim_harness.verify.transports.auth", *map(str, args)],
                          capture_output=True, text=True, env=env, cwd=cwd, timeout=60)


def test_key_readable_by_others_is_warned_about(tmp_path):
    k = new_key_file(tmp_path / "k")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_key(k)                                  # 0600: silent
    os.chmod(k, 0o644)
    with pytest.warns(KeyFilePermissionWarning, match=r"k: readable by group/others \(mode 644\); chmod 600"):
        assert len(load_key(k)) == 32


def _private(path, text):
    path.write_text(text)
    os.chmod(path, 0o600)


def test_all_zero_or_repeated_byte_key_is_refused(tmp_path):
    _private(tmp_path / "zero", "00" * 32)
    with pytest.raises(KeyFileError, match="zero: every byte of the key is 0x00: not a key"):
        load_key(tmp_path / "zero")
    _private(tmp_path / "same", "a5" * 16)
    with pytest.raises(KeyFileError, match="same: every byte of the key is 0xa5: not a key"):
        load_key(tmp_path / "same")
    _private(tmp_path / "short", "0123456789abcdef")
    with pytest.raises(KeyFileError, match=r"short: 8 bytes; a key has 16\.\.64"):
        load_key(tmp_path / "short")


def test_key_inside_the_repository_is_refused(tmp_path):
    inside = ROOT / "tests" / "stubs" / "k.key"
    assert not inside.exists()
    with pytest.raises(KeyFileError, match="inside the repository"):
        new_key_file(inside)
    assert not inside.exists()
    # a symlink from outside into the repository is the repository too
    target = ROOT / "README.md"
    link = tmp_path / "link.key"
    link.symlink_to(target)
    with pytest.raises(KeyFileError, match="inside the repository"):
        load_key(link)
    proc = _cli("header", os.environ["TVCFDI_KEY_FILE"], ROOT / "tests" / "stubs" / "tvcfdi_key.h")
    assert proc.returncode == 2 and "inside the repository" in proc.stderr and "Traceback" not in proc.stderr
    assert not (ROOT / "tests" / "stubs" / "tvcfdi_key.h").exists()


def test_default_key_names_are_ignored_by_git():
    for name in ("x.key", "tvcfdi_key.h", "sub/dir/tvcfdi_key.h", "tvcfdi.key"):
        assert subprocess.run(["git", "check-ignore", "-q", "--no-index", name], cwd=ROOT).returncode == 0, name


def test_the_read_is_bounded(tmp_path):
    proc = _cli("header", "/dev/zero", tmp_path / "out.h")
    assert proc.returncode == 2 and "/dev/zero: not a regular file" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "out.h").exists()
    big = tmp_path / "big"
    with open(big, "wb") as fh:                      # sparse: 1 GB that is never read
        fh.truncate(1 << 30)
    os.chmod(big, 0o600)
    with pytest.raises(KeyFileError, match=r"big: 1073741824 bytes; a key file holds at most 4096"):
        load_key(big)


def test_new_prints_what_it_wrote_without_a_warning(tmp_path):
    proc = _cli("new", tmp_path / "fresh.key")
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == "", proc.stderr          # no RuntimeWarning of runpy
    assert f"wrote a new 32-byte key to {tmp_path / 'fresh.key'} (mode 0600)" in proc.stdout
    assert len(load_key(tmp_path / "fresh.key")) == 32
    proc = _cli("header", tmp_path / "fresh.key", tmp_path / "k.h")
    assert proc.returncode == 0 and proc.stderr == "" and f"wrote {tmp_path / 'k.h'}" in proc.stdout
    proc = _cli("new", tmp_path / "fresh.key")     # never overwritten
    assert proc.returncode == 2 and "exists" in proc.stderr and "Traceback" not in proc.stderr
