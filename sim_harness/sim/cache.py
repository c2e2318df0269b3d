"""A build cache that only its user can write: compiled code is loaded from it.

Compiled libraries and programs (the twin's plant kernel, the verifier's
frame node builds) are cached so that a test run or a campaign compiles each
once. Loading a shared library runs its constructors, so a cache another
local user can write is a way to run code as the user who loads it. The
rules, checked on every use:

* the directory is ``$TVCFDI_CACHE``, else ``$XDG_CACHE_HOME/tvcfdi``, else
  ``~/.cache/tvcfdi``; it is created with mode 0700;
* it must be a directory owned by the current user and writable by nobody
  else (no group or other write bit); otherwise :class:`CacheError`, and
  nothing in it is used;
* every entry handed out is owned by the user, not writable by group or
  others, and its bytes hash (sha256) to the digest recorded when it was
  built (``<name>.sha256`` beside it); a swapped or edited entry is refused.

An entry is a directory ``<cache>/<key>/`` (``key``: a hash of every
input and flag) holding the built file and its digest. Builders build in a
private stage directory of the cache and :func:`publish` it by one rename,
so parallel test workers share entries safely and never see half of one. This module lives in the twin because the twin's kernel
needs it and the twin imports nothing of the generator; the verifier uses
it from here.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import stat
import tempfile
from pathlib import Path

#: environment variable naming the cache directory
CACHE_ENV = "TVCFDI_CACHE"
_DIGEST_SUFFIX = ".sha256"


class CacheError(RuntimeError):
    """The cache directory or one of its entries is not safe to load code from."""


def cache_root() -> Path:
    """The configured cache directory (not created, not checked)."""
    root = os.environ.get(CACHE_ENV)
    if root:
        return Path(root)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache")
    return Path(base) / "tvcfdi"


def _check_private(path: Path, what: str) -> os.stat_result:
    """``path``'s stat if owned by this user and not group/other writable."""
    try:
        st = os.stat(path)
    except OSError as exc:
        raise CacheError(f"{what} {path}: cannot stat ({exc.strerror or exc})") from None
    if st.st_uid != os.geteuid():
        raise CacheError(f"{what} {path} is owned by uid {st.st_uid}, not by you (uid {os.geteuid()}): "
                         f"refusing to load code from it; use a directory of your own ({CACHE_ENV})")
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise CacheError(f"{what} {path} is writable by other users (mode {stat.S_IMODE(st.st_mode):04o}): "
                         f"refusing to load code from it; chmod go-w it or set {CACHE_ENV}")
    return st


def cache_dir() -> Path:
    """The checked cache directory, created 0700 if missing."""
    root = cache_root()
    try:
        root.parent.mkdir(parents=True, exist_ok=True)
        root.mkdir(mode=0o700)
    except FileExistsError:
        pass
    except OSError as exc:
        raise CacheError(f"build cache {root}: cannot create it ({exc.strerror or exc}); "
                         f"set {CACHE_ENV} to a directory of your own") from None
    st = _check_private(root, "build cache")
    if not stat.S_ISDIR(st.st_mode):
        raise CacheError(f"build cache {root} is not a directory; set {CACHE_ENV}")
    return root


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def staging_dir(cache: Path, key: str) -> Path:
    """A new private (0700) directory in ``cache`` to build the entry ``key`` in."""
    return Path(tempfile.mkdtemp(prefix=f".{key}.", suffix=".tmp", dir=cache))


def publish(stage: Path, entry: Path) -> Path:
    """Record the digest of ``stage / entry.name`` beside it, then move the
    whole ``stage`` directory to ``entry.parent`` in one rename; returns
    ``entry``. When another builder published the same key first, its entry
    is kept (and checked when loaded) and ``stage`` is removed."""
    built = stage / entry.name
    os.chmod(built, stat.S_IMODE(os.stat(built).st_mode) & ~(stat.S_IWGRP | stat.S_IWOTH))
    (stage / f"{entry.name}{_DIGEST_SUFFIX}").write_text(_digest(built) + "\n")
    try:
        os.rename(stage, entry.parent)
    except OSError:                               # another worker won the race
        shutil.rmtree(stage, ignore_errors=True)
    return entry


def verified(entry: Path) -> Path | None:
    """``entry`` (``<cache>/<key>/<name>``) if it was built, is private and
    matches its recorded digest; None when it was never built. Raises
    :class:`CacheError` when it is there but not safe to load (wrong owner
    or mode, a symbolic link, no digest, or bytes that changed)."""
    if not os.path.lexists(entry.parent):
        return None
    for path, what in ((entry.parent, "cache entry directory"), (entry, "cache entry")):
        if path.is_symlink():
            raise CacheError(f"{what} {path} is a symbolic link: refusing to load code through it")
    _check_private(entry.parent, "cache entry directory")
    digest_file = entry.parent / f"{entry.name}{_DIGEST_SUFFIX}"
    if not os.path.lexists(entry) or not digest_file.is_file():
        raise CacheError(f"cache entry {entry}: incomplete (no entry or no recorded digest); "
                         "it was not written by a build of this tool; delete it to rebuild")
    _check_private(entry, "cache entry")
    _check_private(digest_file, "cache digest")
    if _digest(entry) != digest_file.read_text().strip():
        raise CacheError(f"cache entry {entry} does not match the digest recorded when it was built: "
                         "it was changed after the build; refusing to load it (delete it to rebuild)")
    return entry
