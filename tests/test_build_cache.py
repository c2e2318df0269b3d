"""The build cache loads compiled code, so another local user must not be able
to plant or swap what is in it (sim_harness.sim.cache).

The attack these tests reproduce: another user creates the cache directory
(world-writable) or an entry in it, holding a shared library whose
constructor runs a command; the next build by this user loads it. Here the
"other user" is uid 4242 (the tests run as root in CI, so chown works; as
another user the ownership cases are skipped, the mode and digest cases
still run).
"""
from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from sim_harness.sim import cache, kernel
from sim_harness.verify.transports import node_build

OTHER_UID = 4242
PLANTED = r'''
#include <stdio.h>
__attribute__((constructor)) static void planted(void) {
    FILE *f = fopen("%s", "w");
    if (f) { fputs("planted code ran\n", f); fclose(f); }
}
'''
as_root = pytest.mark.skipif(os.geteuid() != 0, reason="chown to another uid needs root")


def _plant(path: Path, witness: Path):
    """A shared library at ``path`` whose constructor writes ``witness``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    src = path.parent / "planted.c"
    src.write_text(PLANTED % witness)
    subprocess.run(["gcc", "-shared", "-fPIC", "-o", str(path), str(src)], check=True)
    src.unlink()


@pytest.fixture
def private_cache(tmp_path, monkeypatch):
    root = tmp_path / "cache"
    monkeypatch.setenv(cache.CACHE_ENV, str(root))
    return root


def _kernel_entry(root):
    """Where kernel.build() keeps the library for today's kernel.c, found by a real build."""
    lib = kernel.build()
    assert lib.is_relative_to(root)
    return lib


def test_the_default_cache_is_per_user_and_private(tmp_path, monkeypatch):
    monkeypatch.delenv(cache.CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    root = cache.cache_dir()
    assert root == tmp_path / "xdg" / "tvcfdi"
    assert (root.stat().st_mode & 0o777) == 0o700
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache.cache_root() == tmp_path / "home" / ".cache" / "tvcfdi"


def test_a_world_writable_cache_directory_is_refused(private_cache, tmp_path):
    lib = _kernel_entry(private_cache)
    witness = tmp_path / "witness"
    shutil.rmtree(lib.parent)
    _plant(lib, witness)
    os.chmod(private_cache, 0o777)
    with pytest.raises(cache.CacheError, match="writable by other users"):
        kernel.build()
    assert not witness.exists()


@as_root
def test_a_cache_directory_of_another_user_is_refused(private_cache, tmp_path):
    lib = _kernel_entry(private_cache)
    os.chown(private_cache, OTHER_UID, OTHER_UID)
    with pytest.raises(cache.CacheError, match=f"owned by uid {OTHER_UID}"):
        kernel.build()


@as_root
def test_an_entry_planted_by_another_user_is_never_loaded(private_cache, tmp_path):
    lib = _kernel_entry(private_cache)
    witness = tmp_path / "witness"
    digest = (lib.parent / f"{lib.name}.sha256").read_text()
    _plant(lib, witness)                       # the attacker's library under the expected name
    (lib.parent / f"{lib.name}.sha256").write_text(digest)
    os.chown(lib, OTHER_UID, OTHER_UID)
    with pytest.raises(cache.CacheError, match="owned by uid"):
        kernel.build()
    assert not witness.exists()


def test_a_swapped_library_fails_its_digest_and_is_never_loaded(private_cache, tmp_path):
    lib = _kernel_entry(private_cache)
    witness = tmp_path / "witness"
    _plant(lib, witness)                       # same owner and mode, other bytes
    with pytest.raises(cache.CacheError, match="does not match the digest"):
        kernel.build()
    assert not witness.exists()
    ctypes.CDLL(str(lib))                      # the witness proves the planted code would have run
    assert witness.exists()


def test_a_symlinked_entry_is_refused(private_cache, tmp_path):
    lib = _kernel_entry(private_cache)
    elsewhere = tmp_path / "elsewhere"
    shutil.move(str(lib.parent), elsewhere)
    lib.parent.symlink_to(elsewhere)
    with pytest.raises(cache.CacheError, match="symbolic link"):
        kernel.build()


def test_the_node_build_uses_the_same_checked_cache(private_cache, tmp_path):
    lib = node_build.host_library(model="echo")
    assert lib.is_relative_to(private_cache)
    assert not any(p.name.endswith(".h") for p in lib.parent.iterdir()), "the key header is not kept"
    witness = tmp_path / "witness"
    _plant(lib, witness)
    with pytest.raises(cache.CacheError, match="does not match the digest"):
        node_build.host_library(model="echo")
    assert not witness.exists()


def test_a_rebuild_after_removal_works_and_is_verified(private_cache):
    lib = _kernel_entry(private_cache)
    shutil.rmtree(lib.parent)
    assert kernel.build() == lib and cache.verified(lib) == lib
