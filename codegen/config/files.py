"""Whole-or-nothing file writes: the one atomic write of the tool.

``write_atomic(path, content)`` writes ``content`` to a temporary file beside
``path`` (same directory, so the rename stays on one file system) and renames
it over ``path`` only when the write completed: a reader, an interruption or
a failed check sees the old file or the new one, never half of one. It lives
in the lowest generator layer so every layer above may call it; the bench twin
(``sim_harness.sim``, which imports nothing of the generator) keeps its own
copy, :func:`sim_harness.sim.files.write_atomic`, with the same contract.
"""
from __future__ import annotations

import os
from pathlib import Path


def write_atomic(path, content, *, mode=None):
    """Write ``content`` to ``path`` whole or not at all; returns the path.

    ``content``: ``bytes``, ``str`` (UTF-8) or a callable ``write(tmp)`` that
    writes the temporary file itself (and may raise to refuse it: nothing is
    replaced then). ``mode``: permission bits of a new file created before any
    byte is written (0o600 for a secret), else the umask's default."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        if mode is not None:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode))
        if callable(content):
            content(tmp)
        elif isinstance(content, str):
            tmp.write_text(content, encoding="utf-8")
        else:
            tmp.write_bytes(content)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
