"""Whole-or-nothing file writes of the bench twin (its logs).

The same contract as :func:`codegen.config.files.write_atomic`, the tool's
one atomic write; the twin keeps this copy because it imports nothing of the
generator (the layer rule of docs/architecture.md)."""
from __future__ import annotations

import os
from pathlib import Path


def write_atomic(path, write):
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it
    over ``path``; on any failure the old file stays and the temporary goes."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
