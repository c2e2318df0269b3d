"""The bench, read once: one TOML parse of a bench configuration serves the
generator's view (:class:`codegen.config.BenchConfig`: identified parameters,
``[fdi]``, ``[fixedpoint]``, ``[frames]``) and the twin's
(:class:`sim_harness.sim.config.Config`: ``[axes.*.bench]``, ``[sensors]``,
``[simulator]``). The workflows take a :class:`Bench` and hand its parts
down; nothing below re-reads the file.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from codegen.config import DEFAULT_CONFIG, BenchConfig, parse_config, read_toml
from sim_harness.sim.config import Config as TwinConfig


@dataclass(frozen=True)
class Bench:
    """A bench configuration as the generator reads it (``config``) and as the
    twin reads it (``twin``), from one parse of ``path``."""

    path: Path
    config: BenchConfig
    twin: TwinConfig


def load_bench(source=None) -> Bench:
    """The :class:`Bench` of a configuration file (default: the Fly Safe
    bench), or ``source`` itself when it is one already."""
    if isinstance(source, Bench):
        return source
    path = Path(source) if source is not None else DEFAULT_CONFIG
    data = read_toml(path)
    return Bench(path, parse_config(data, path), TwinConfig(data, str(path)))
