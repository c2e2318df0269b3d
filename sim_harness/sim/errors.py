"""Errors for bad input files: each names the file and the offending field."""
from __future__ import annotations

import math
import tomllib


class InputFileError(ValueError):
    """A configuration, scenario or profile file is invalid.

    ``path`` is the file, ``field`` the dotted name of the offending entry
    (or a CSV column/line), ``message`` what is wrong with it.
    """

    def __init__(self, path, field: str, message: str):
        self.path = str(path)
        self.field = field
        self.message = message
        super().__init__(f"{self.path}: {field}: {message}")


class ConfigError(InputFileError):
    """Invalid bench configuration (TOML)."""


class ScenarioError(InputFileError):
    """Invalid fault scenario (TOML)."""


class ProfileError(InputFileError):
    """Invalid reference profile (CSV or parameters)."""


class LogError(InputFileError):
    """A simulation or bench log (``.npz``/``.csv``) that cannot be read."""


def checked_number(value, error, positive=False, magnitude=None):
    """``value`` as a float if it is a number (not a bool), finite, above 0
    when ``positive``, with ``|value|`` in ``magnitude = (lo, hi)`` (0 allowed
    unless ``positive``); else raise ``error(reason)``. The twin's own check:
    it stays independent of the generator (docs/architecture.md), whose inputs
    pass :func:`codegen.config.finite_number` with the same rule."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise error(f"{value!r} is not a number")
    try:
        val = float(value)
    except OverflowError:
        val = math.inf
    if not math.isfinite(val) or (positive and val <= 0):
        raise error(f"{value!r} must be a finite{' positive' if positive else ''} number")
    if magnitude is not None and val != 0 and not magnitude[0] <= abs(val) <= magnitude[1]:
        raise error(f"{value!r} is outside the supported magnitude range {magnitude[0]:g} .. {magnitude[1]:g}")
    return val


def read_toml(path, error: type[InputFileError]) -> dict:
    """Parse a TOML file; a missing file or a syntax error raises ``error``
    naming the file (field ``<file>`` or ``<syntax>``). The twin imports
    nothing of the generator (docs/architecture.md), so it keeps this one
    read of its own; the generator's is :func:`codegen.config.values.read_toml`."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise error(path, "<file>", "no such file") from None
    except IsADirectoryError:
        raise error(path, "<file>", "is a directory") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(path, "<syntax>", str(exc)) from None
    except UnicodeDecodeError as exc:
        raise error(path, "<file>", f"not a UTF-8 text file (byte {exc.start}); expected TOML") from None
    except OSError as exc:
        raise error(path, "<file>", f"cannot read ({exc.strerror or exc})") from None
