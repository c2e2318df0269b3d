"""The checks every configuration value passes, and the TOML reader.

Each typed section of :mod:`codegen.config` is built from its table by these
functions, so a bad value reads the same wherever it is: ``file [table].key:
what is wrong``, raised as :class:`ConfigError` (exit status 2 on the CLI).
"""
from __future__ import annotations

import math
import tomllib

#: highest firmware sample rate (Hz): the simulator and the equivalence check
#: hold every sample of a run in memory (40 s at 100 kHz is already 4e6 ticks)
MAX_SAMPLE_RATE_HZ = 1e5
#: largest finite float32: thresholds and coefficients travel as float32
FLOAT32_MAX = 3.4028234663852886e38


class ConfigError(ValueError):
    """A configuration file that cannot be used; the message names file and field."""


def _config_error(key, why):
    return ConfigError(f"{key}: {why}")


def finite_number(value, key, positive=False, magnitude=None, error=_config_error):
    """``value`` as a float if it is a number (not a bool), finite, above 0
    when ``positive``, and with ``|value|`` in ``magnitude = (lo, hi)`` (0
    allowed unless ``positive``); otherwise raise ``error(key, reason)``
    (default :class:`ConfigError` "key: reason").

    The one check every input number passes: configuration, model-file
    parameters, command-line values (``key`` names the field or option)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise error(key, f"{value!r} is not a number")
    try:
        val = float(value)
    except OverflowError:
        val = math.inf
    if not math.isfinite(val) or (positive and val <= 0):
        raise error(key, f"{value!r} must be a finite{' positive' if positive else ''} number")
    if magnitude is not None and val != 0 and not magnitude[0] <= abs(val) <= magnitude[1]:
        raise error(key, f"{value!r} is outside the supported magnitude range "
                         f"{magnitude[0]:g} .. {magnitude[1]:g}")
    return val


def finite_positive(value, key, magnitude=None, error=_config_error):
    """:func:`finite_number` with ``positive=True``."""
    return finite_number(value, key, True, magnitude, error)


def count(value, key, lo, hi):
    """``value`` as an int if it is an integer (not a bool) in ``[lo, hi]``."""
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ConfigError(f"{key}: {value!r} must be an integer in [{lo}, {hi}]")
    return int(value)


def sample_rate(value, key):
    """A sample rate (Hz): finite, positive, at most :data:`MAX_SAMPLE_RATE_HZ`."""
    rate = finite_positive(value, key)
    if rate > MAX_SAMPLE_RATE_HZ:
        raise ConfigError(f"{key}: {rate:g} Hz exceeds the supported maximum {MAX_SAMPLE_RATE_HZ:g} Hz")
    return rate


def below_nyquist(freq_hz, rate_hz, key):
    """Raise unless ``freq_hz`` is below half of ``rate_hz``."""
    if not freq_hz < rate_hz / 2:
        raise ConfigError(f"{key}: {freq_hz} Hz is not below the Nyquist frequency {rate_hz / 2} Hz")


def table(data, key, where, required=True):
    """``data[key]`` when it is a table; ``{}`` when absent and not ``required``."""
    if key not in data and not required:
        return {}
    val = data.get(key)
    if not isinstance(val, dict):
        raise ConfigError(f"{where}: {'missing table' if key not in data else 'expected a table'} [{key}]")
    return val


def known_keys(tab, keys, where):
    """Raise on a key of ``tab`` not in ``keys``, naming both."""
    unknown = sorted(set(tab) - set(keys))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; expected {list(keys)}")


def read_toml(path, what="configuration", error=ConfigError, max_bytes=None):
    """The parsed TOML file ``path`` (a ``what`` file); every failure an
    ``error`` whose message starts with the path. ``max_bytes``: refuse a
    larger file without reading it whole (model files: a size bound)."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read() if max_bytes is None else fh.read(max_bytes + 1)
        if max_bytes is not None and len(raw) > max_bytes:
            raise error(f"{path}: larger than {max_bytes // 1024} KiB; a {what} file is a short TOML text")
        return tomllib.loads(raw.decode("utf-8"))
    except FileNotFoundError:
        raise error(f"{path}: no such {what} file") from None
    except IsADirectoryError:
        raise error(f"{path}: is a directory, not a {what} file") from None
    except OSError as exc:
        raise error(f"{path}: cannot read ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML ({exc})") from None
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not a UTF-8 text file (byte {exc.start}); a {what} is TOML") from None
    except RecursionError:
        raise error(f"{path}: nested too deeply to read as TOML") from None
