"""Errors for bad input files: each names the file and the offending field."""
from __future__ import annotations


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
