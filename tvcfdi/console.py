"""The console entry points' common behaviour: one-line warnings and errors,
Ctrl-C, a closed pipe, the version, plain help texts.

* a warning prints as one line ``<prog>: warning: ...``;
* bad input (:data:`INPUT_ERRORS`) as ``<prog>: error: ...``, exit status
  :data:`EXIT_BAD_INPUT` (:func:`input_error`, the one place that says it);
* Ctrl-C as ``<prog>: interrupted``, exit status :data:`EXIT_INTERRUPTED`;
* a reader that closed the pipe (``tvcfdi analyze ... | head``) ends the
  command quietly with the shell's status for SIGPIPE, :data:`EXIT_PIPE`.
"""
from __future__ import annotations

import functools
import importlib.metadata
import os
import re
import sys
import tomllib
import warnings
from pathlib import Path

from codegen.c.output import OutputError

EXIT_BAD_INPUT = 2
#: 128 + SIGINT, as a shell reports it
EXIT_INTERRUPTED = 130
#: 128 + SIGPIPE, as a shell reports a command whose reader went away
EXIT_PIPE = 141
#: exceptions that mean bad input or a refused output (ModelError, ConfigError, SynthesisError,
#: InputFileError are ValueErrors); a closed pipe is not one of them
INPUT_ERRORS = (ValueError, OSError, OutputError)


def input_error(prog, exc):
    """Print ``<prog>: error: <exc>`` on stderr; returns :data:`EXIT_BAD_INPUT`.
    A :class:`BrokenPipeError` is raised again (the entry point ends quietly)."""
    if isinstance(exc, BrokenPipeError):
        raise exc
    print(f"{prog}: error: {exc}", file=sys.stderr)
    return EXIT_BAD_INPUT


def version():
    """The installed distribution's version, else the one pyproject.toml states."""
    try:
        return importlib.metadata.version("tvc-fdi")
    except importlib.metadata.PackageNotFoundError:
        with open(Path(__file__).resolve().parents[1] / "pyproject.toml", "rb") as fh:
            return tomllib.load(fh)["project"]["version"]


_ROLE = re.compile(r":(?:[a-z]+:)*[a-z]+:`~?([^`]+)`")


def plain(text):
    """A docstring as plain help text: ``:func:`a.b``` -> ``a.b``, ````x```` -> ``x``."""
    return _ROLE.sub(r"\1", text or "").replace("``", "")


def _quiet_pipe():
    """Point stdout at /dev/null so the interpreter's last flush cannot fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def entry_point(prog):
    """Decorate a console ``main(argv)`` with the behaviour of the module docstring."""
    def decorate(main):
        @functools.wraps(main)
        def run(argv=None):
            with warnings.catch_warnings():
                warnings.showwarning = lambda message, *_a, **_k: print(f"{prog}: warning: {message}",
                                                                       file=sys.stderr)
                try:
                    code = main(argv)
                    sys.stdout.flush()          # a closed pipe shows here, not at interpreter exit
                    return code
                except KeyboardInterrupt:
                    print(f"{prog}: interrupted", file=sys.stderr)
                    return EXIT_INTERRUPTED
                except BrokenPipeError:
                    _quiet_pipe()
                    return EXIT_PIPE
        return run
    return decorate
