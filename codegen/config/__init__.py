"""The configuration layer: every TOML table the generator reads, parsed
once into typed sections by one loader per file kind, with shared
validators (:mod:`codegen.config.values`).

- :func:`load_config`: a bench configuration (``configs/*.toml``) ->
  :class:`BenchConfig` with ``axes``, ``preprocessing``, ``fdi``
  (:mod:`~codegen.config.fdi`), ``fixedpoint`` (:mod:`~codegen.config.fixedpoint`)
  and ``frames`` (:mod:`~codegen.config.frames`);
- :func:`load_model_config`: the FDI configuration of a user's model
  (``tvcfdi generate --config``) -> :class:`ModelConfig`, same sections.

Nothing above this layer reads a TOML table itself.
"""
from codegen.config.axes import AXIS_PARAMETERS, MAGNITUDE_RANGE
from codegen.config.bench import DEFAULT_CONFIG, BenchConfig, Preprocessing, load_config, parse_config
from codegen.config.model import MODEL_CONFIG_TABLES, ModelConfig, SimulationSettings, load_model_config
from codegen.config.values import (FLOAT32_MAX, MAX_SAMPLE_RATE_HZ, ConfigError, finite_number, finite_positive,
                                   read_toml)

__all__ = ["AXIS_PARAMETERS", "MAGNITUDE_RANGE", "DEFAULT_CONFIG", "BenchConfig", "Preprocessing", "load_config", "parse_config",
           "MODEL_CONFIG_TABLES", "ModelConfig", "SimulationSettings", "load_model_config", "FLOAT32_MAX",
           "MAX_SAMPLE_RATE_HZ", "ConfigError", "finite_number", "finite_positive", "read_toml"]
