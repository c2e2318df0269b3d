"""Errors for bad input files: each names the file and the offending field."""
from __future__ import annotations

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


def read_toml(path, error: type[InputFileError]) -> dict:
    """Parse a TOML file; a missing file or a syntax error raises ``error``
    naming the file (field ``<file>`` or ``<syntax>``)."""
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
