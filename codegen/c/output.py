"""Safe output directories for the generators.

A generator writes only into a directory that is new, empty, or one it
wrote before. The last kind is recognised by the marker file ``MARKER``,
which lists every top-level entry the generator created there; a
regeneration replaces exactly those entries and refuses to run if the
directory holds anything else (a user's file is never renamed, overwritten
or deleted). A file, a read-only directory or a foreign non-empty directory
given as the output is refused with :class:`OutputError`.

The new files are staged in a hidden sibling directory and moved in only
when the whole run succeeded, so a failed run leaves the previous output
as it was. SIGTERM is turned into an exception while a stage is open, so its
temporary directory is removed; the stage left by a SIGKILL is recognised
by its own marker and the dead process id in its name, and removed by the
next run into the same directory.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import signal
import stat
import tempfile
from pathlib import Path

MARKER = ".tvcfdi-output"
_STAGE_MARKER = ".tvcfdi-stage"
_HEADER = ("# Written by tvc-fdi ({tool}). A later run may replace every entry listed here;\n"
           "# it refuses to touch a directory that holds anything else.\n")


class OutputError(RuntimeError):
    """The output path cannot be written safely; the message says why and where."""


def owned_entries(out):
    """Entries listed in ``out``'s marker (the ones a regeneration may replace), or None.

    The marker is a regular file of ``out`` (not a link) and each entry a
    plain top-level name: no ``/``, no ``.`` or ``..``, no NUL, and an entry
    present in ``out`` is not a symbolic link that points outside it. A
    marker breaking any rule was not written by this tool (an edited or
    planted marker could otherwise make a regeneration delete outside
    ``out``), so :class:`OutputError` is raised and nothing is touched.
    """
    out = Path(out)
    marker = out / MARKER
    if marker.is_symlink():
        raise OutputError(f"--out {out}: {MARKER} is a symbolic link; this tool writes it as a plain file, "
                          "nothing was changed")
    if not marker.is_file():
        return None
    try:
        with open(marker, "rb") as fh:
            data = fh.read(_MARKER_LIMIT + 1)
    except OSError as exc:
        raise OutputError(f"--out {out}: cannot read {MARKER} ({exc.strerror or exc})") from None
    if len(data) > _MARKER_LIMIT:
        raise OutputError(f"--out {out}: {MARKER} is over {_MARKER_LIMIT} bytes; not a marker this tool wrote, "
                          "nothing was changed")
    names = set()
    for number, line in enumerate(data.decode("utf-8", errors="replace").splitlines(), 1):
        name = line.strip()
        if not name or name.startswith("#"):
            continue
        why = _bad_entry(out, name)
        if why:
            raise OutputError(f"--out {out}: {MARKER} line {number}: {name!r} {why}; the marker was not "
                              "written by this tool, nothing was changed")
        names.add(name)
    return names


#: a marker lists a few dozen names; anything far larger was not written by this tool
_MARKER_LIMIT = 64 * 1024


def _bad_entry(out, name):
    """Why ``name`` cannot be an entry this tool created in ``out``, or None."""
    if "/" in name or "\\" in name or "\0" in name:
        return "is not a plain top-level name (it holds a path separator or NUL)"
    if name in (".", ".."):
        return "names the directory itself or its parent"
    if len(name.encode("utf-8", errors="surrogateescape")) > 255:
        return "is longer than a file name can be (255 bytes)"
    path = out / name
    try:
        is_link = path.is_symlink()
    except OSError as exc:
        return f"cannot be examined ({exc.strerror or exc})"
    if is_link:
        target = Path(os.path.realpath(path))
        if not target.is_relative_to(Path(os.path.realpath(out))):
            return f"is a symbolic link that leaves the directory (to {target})"
    return None


def check_writable(out):
    """Raise :class:`OutputError` unless ``out`` may receive a generator's output."""
    out = Path(out)
    if not out.exists():
        parent = next(p for p in out.absolute().parents if p.exists())
        if not parent.is_dir():
            raise OutputError(f"--out {out}: {parent} is a file, not a directory")
        return
    if not out.is_dir():
        raise OutputError(f"--out {out}: a file is there; give a new or empty directory, "
                          "or one this tool generated")
    if not out.stat().st_mode & stat.S_IWUSR:
        raise OutputError(f"--out {out}: the directory is read-only; the tool does not change its mode")
    entries = {p.name for p in out.iterdir()}
    if not entries:
        return
    owned = owned_entries(out)
    if owned is None:
        raise OutputError(f"--out {out}: the directory is not empty and was not generated by tvc-fdi "
                          f"(no {MARKER} file); give a new or empty directory, nothing was changed")
    foreign = sorted(entries - owned - {MARKER})
    if foreign:
        raise OutputError(f"--out {out}: holds entries the tool did not create ({', '.join(foreign[:5])}"
                          f"{', ...' if len(foreign) > 5 else ''}); move them away, nothing was changed")


def _is_stale_stage(path):
    """A hidden stage directory of ours whose process is gone (left by SIGKILL)."""
    name = path.name
    if not (name.startswith(".") and ".stage-" in name and (path / _STAGE_MARKER).is_file()):
        return False
    try:
        pid = int(name.rsplit("-", 2)[-2])
    except (ValueError, IndexError):
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


def _remove_stale_stages(parent, out_name):
    for p in parent.iterdir() if parent.is_dir() else ():
        if p.name.startswith(f".{out_name}.stage-") and _is_stale_stage(p):
            shutil.rmtree(p, ignore_errors=True)


@contextlib.contextmanager
def _sigterm_raises():
    """Inside the block SIGTERM raises SystemExit(143) so cleanups run (main thread only)."""
    try:
        previous = signal.signal(signal.SIGTERM, _raise_on_sigterm)
    except ValueError:           # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _raise_on_sigterm(signum, frame):
    raise SystemExit(128 + signum)


@contextlib.contextmanager
def staged_output(out, tool="generate-firmware", keep_others=False):
    """Yield a temporary directory; on success its entries become ``out``'s.

    ``out`` is checked first (:func:`check_writable`); on success the entries
    listed in the old marker are removed, the new ones moved in and a new
    marker written. With ``keep_others`` only the old entries the stage
    replaces are removed: the others stay, and the marker lists both (a
    command whose runs add files side by side, such as ``tvcfdi simulate``). ``out`` itself keeps its inode and mode when it existed;
    a new ``out`` gets the mode ``mkdir`` would give it (0777 & ~umask).
    On any failure, or SIGTERM, the stage is removed and ``out`` is untouched.
    """
    out = Path(out).absolute()
    check_writable(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        _remove_stale_stages(out.parent, out.name)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.stage-{os.getpid()}-", dir=out.parent))
    except OSError as exc:
        raise OutputError(f"--out {out}: cannot write beside it in {out.parent} ({exc.strerror or exc})") from None
    with _sigterm_raises():
        try:
            (tmp / _STAGE_MARKER).write_text("")
            yield tmp
            (tmp / _STAGE_MARKER).unlink()
            check_writable(out)          # nothing appeared meanwhile
            _commit(tmp, out, tool, keep_others)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise


def _commit(tmp, out, tool, keep_others=False):
    entries = sorted(p.name for p in tmp.iterdir())
    kept = sorted((owned_entries(out) or set()) - set(entries)) if keep_others and out.exists() else []
    kept = [e for e in kept if (out / e).exists() or (out / e).is_symlink()]
    (tmp / MARKER).write_text(_HEADER.format(tool=tool) + "".join(f"{e}\n" for e in sorted(entries + kept)))
    if not out.exists():
        umask = os.umask(0)
        os.umask(umask)
        tmp.chmod(0o777 & ~umask)
        os.replace(tmp, out)
        return
    trash = tmp / ".previous"
    trash.mkdir()
    for name in sorted(((owned_entries(out) or set()) - set(kept)) | {MARKER}):
        if (out / name).exists() or (out / name).is_symlink():
            os.replace(out / name, trash / name)
    for name in entries + [MARKER]:
        os.replace(tmp / name, out / name)
    shutil.rmtree(tmp, ignore_errors=True)


def check_own_file(path, header, tool):
    """Raise :class:`OutputError` unless the file output ``path`` may be
    written: it does not exist, or it is a regular file whose first line
    begins with ``header``, what ``tool`` writes first (the one-file form of the
    marker rule: a user's file is never overwritten)."""
    path = Path(path)
    if path.is_symlink() or (path.exists() and not path.is_file()):
        raise OutputError(f"--out {path}: not a regular file; give a new file name, nothing was changed")
    if not path.exists():
        parent = next(p for p in path.absolute().parents if p.exists())
        if not parent.is_dir():
            raise OutputError(f"--out {path}: {parent} is a file, not a directory")
        return
    try:
        with open(path, "rb") as fh:
            first = fh.read(len(header.encode())).decode("utf-8", errors="replace")
    except OSError as exc:
        raise OutputError(f"--out {path}: cannot read it ({exc.strerror or exc})") from None
    if first != header:
        raise OutputError(f"--out {path}: exists and was not written by {tool} (it does not begin with "
                          f"{header!r}); give a new file name, nothing was changed")
