"""Bench configuration: the TOML file of ``configs/`` as a validated object.

The simulator reads only ``[firmware]``, ``[preprocessing]``, ``[sensors]``,
``[axes.<axis>.identified]`` (what the firmware believes: L_a, L_g for the
set-point conversion), ``[axes.<axis>.bench]`` (the true plant) and
``[simulator.*]``.  Every lookup that fails names the file and field.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sim_harness.sim.errors import ConfigError, checked_number, read_toml

AXES = ("pitch", "yaw")
#: values the simulator divides by or counts with: finite, above 0, of magnitude
#: within MAGNITUDE_RANGE (an IMU at 1e-300 Hz overflows its period)
POSITIVE = ("firmware.sample_rate_hz", "firmware.log_period_s", "sensors.imu.rate_hz",
            "simulator.substeps_per_ms", "sensors.encoder_counts_per_rev")
MAGNITUDE_RANGE = (1e-12, 1e12)
DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "fly_safe.toml"


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in over.items():
        parts = key.split(".")
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        leaf = parts[-1]
        if isinstance(value, dict) and isinstance(node.get(leaf), dict):
            node[leaf] = _merge(node[leaf], value)
        else:
            node[leaf] = copy.deepcopy(value)
    return out


@dataclass(frozen=True)
class Config:
    """A loaded configuration: ``data`` is the raw TOML tree, ``path`` its file."""

    data: dict
    path: str = "<memory>"
    axes: tuple[str, ...] = field(default=AXES)

    def get(self, dotted: str, kind: type = float, default: Any = ...) -> Any:
        """Value at ``dotted`` (e.g. ``"simulator.drive.current_kp"``), type-checked."""
        node: Any = self.data
        for part in dotted.split("."):
            if not isinstance(node, dict) or part not in node:
                if default is not ...:
                    return default
                raise ConfigError(self.path, dotted, "missing")
            node = node[part]
        value = _check(self.path, dotted, node, kind)
        if dotted in POSITIVE:
            checked_number(value, lambda why: ConfigError(self.path, dotted, why), True, MAGNITUDE_RANGE)
        return value

    def unknown_keys(self, keys) -> list:
        """The dotted ``keys`` that name no value of this configuration (a
        misspelt ``--set`` key would otherwise be merged in and ignored)."""
        missing = []
        for key in keys:
            node = self.data
            for part in key.split("."):
                if not isinstance(node, dict) or part not in node:
                    missing.append(key)
                    break
                node = node[part]
        return missing

    def with_overrides(self, overrides: dict | None) -> "Config":
        """A copy with ``overrides`` deep-merged; keys may be dotted."""
        if not overrides:
            return self
        return Config(_merge(self.data, overrides), self.path + " (+overrides)", self.axes)

    # convenience accessors -------------------------------------------------
    def bench(self, axis: str, name: str, kind: type = float) -> Any:
        return self.get(f"axes.{axis}.bench.{name}", kind)

    def identified(self, axis: str, name: str) -> float:
        return self.get(f"axes.{axis}.identified.{name}")

    @property
    def sample_period(self) -> float:
        return 1.0 / self.get("firmware.sample_rate_hz")

    @property
    def log_period(self) -> float:
        return self.get("firmware.log_period_s")


def _check(path: str, dotted: str, value: Any, kind: type) -> Any:
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(path, dotted, f"expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(path, dotted, f"must be finite, got {value!r}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(path, dotted, f"expected an integer, got {value!r}")
        return value
    if kind is str and not isinstance(value, str):
        raise ConfigError(path, dotted, f"expected a string, got {value!r}")
    if kind is list and not isinstance(value, list):
        raise ConfigError(path, dotted, f"expected a list, got {value!r}")
    if kind is dict and not isinstance(value, dict):
        raise ConfigError(path, dotted, f"expected a table, got {value!r}")
    return value


def load_config(source: "str | Path | Config | dict | None" = None,
                overrides: dict | None = None) -> Config:
    """Load a bench configuration.

    ``source`` is a TOML path, an existing :class:`Config`, a raw dict, or
    ``None`` for the built-in Fly Safe file.  ``overrides`` (dotted keys
    allowed) are merged on top, e.g. ``{"axes.pitch.bench.eta": 1.0}``.
    """
    if isinstance(source, Config):
        cfg = source
    elif isinstance(source, dict):
        cfg = Config(copy.deepcopy(source))
    else:
        path = Path(source) if source is not None else DEFAULT_CONFIG
        cfg = Config(read_toml(path, ConfigError), str(path))
    return cfg.with_overrides(overrides)
