"""The FDI configuration of a user's model (``tvcfdi generate --config``):
the bench configuration's tables where they mean the same (``[firmware]
sample_rate_hz``, ``[preprocessing] analog_lowpass_hz/q``, ``[fdi]``,
``[fixedpoint]``) plus ``[simulation]``; every value may be left out, and
``tvcfdi generate`` derives it by the rules of docs/generate.md.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from codegen.config.bench import Preprocessing, Sections
from codegen.config.fdi import FDISettings, parse_fdi
from codegen.config.fixedpoint import FixedSettings, parse_fixedpoint
from codegen.config.values import (ConfigError, below_nyquist, finite_number, finite_positive, known_keys,
                                   read_toml, sample_rate)

#: tables an FDI configuration may have (docs/generate.md)
MODEL_CONFIG_TABLES = ("meta", "firmware", "preprocessing", "fdi", "fixedpoint", "simulation")
SIMULATION_KEYS = ("duration_s", "seed", "amplitude", "fault_size", "noise_sigma", "closed_loop")


@dataclass(frozen=True)
class SimulationSettings:
    """``[simulation]``: the linear simulation of the model that verifies the
    generated C and, without configured thresholds, sizes them.

    ``duration_s``/``sample_rate_hz``: None = derived from the model's
    dynamics; ``amplitude``: peak of each control/disturbance's multisine
    (SI, default 1); ``fault_size``: each fault's test step (SI; default: sized
    by ``tvcfdi generate``'s rule, docs/generate.md);
    ``noise_sigma``: standard deviation of each noise input, or of white
    sensor noise added to an output's reading (SI, default 0);
    ``closed_loop``: close the simulation's stabilising state feedback on the
    modes it moves (integrators, unstable and very slow poles; default True,
    :mod:`codegen.fdi.simulation`)."""

    duration_s: float | None
    seed: int
    amplitude: dict
    fault_size: dict
    noise_sigma: dict
    closed_loop: bool = True


@dataclass(frozen=True)
class ModelConfig(Sections):
    """A user's model configuration in the shape :func:`design_firmware` reads
    (``name``, ``path``, ``sample_rate_hz``, ``preprocessing``, ``axes``,
    ``fdi``, ``fixedpoint``) plus its ``simulation`` section.
    ``sample_rate_hz`` and ``fdi.inhibit_samples`` are None where the file is
    silent, until ``tvcfdi generate`` derives them."""

    name: str
    path: Path | str
    sample_rate_hz: float | None
    preprocessing: Preprocessing
    axes: dict
    fdi: FDISettings
    fixedpoint: FixedSettings
    simulation: SimulationSettings


def _signal_numbers(tab, names, where, role):
    """``{signal: value}`` of a ``[simulation.<role>]`` table, names checked."""
    if not isinstance(tab, dict):
        raise ConfigError(f"{where}: expected a table of {role} names to numbers")
    unknown = sorted(set(tab) - set(names))
    if unknown:
        raise ConfigError(f"{where}: {unknown} are not {role} of the model; its {role}: {list(names)}")
    return {k: finite_number(v, f"{where}.{k}") for k, v in tab.items()}


def _flag(value, where):
    if not isinstance(value, bool):
        raise ConfigError(f"{where}: {value!r} must be true or false")
    return value


def _simulation(sim, model, where):
    known_keys(sim, SIMULATION_KEYS, where)
    seed = sim.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"{where}.seed: {seed!r} must be a non-negative integer")
    excited = [s.name for s in model.controls + model.disturbances]
    simulation = SimulationSettings(
        finite_positive(sim["duration_s"], f"{where}.duration_s") if "duration_s" in sim else None, seed,
        _signal_numbers(sim.get("amplitude", {}), excited, f"{where}.amplitude", "controls or disturbances"),
        _signal_numbers(sim.get("fault_size", {}), model.fault_names, f"{where}.fault_size", "faults"),
        _signal_numbers(sim.get("noise_sigma", {}), list(model.noise_names) + [s.name for s in model.outputs],
                        f"{where}.noise_sigma", "noise inputs or outputs"),
        _flag(sim.get("closed_loop", True), f"{where}.closed_loop"))
    if any(v < 0 for v in simulation.amplitude.values()):
        raise ConfigError(f"{where}.amplitude: a peak must not be negative")
    if any(v < 0 for v in simulation.noise_sigma.values()):
        raise ConfigError(f"{where}.noise_sigma: a standard deviation must not be negative")
    if any(v == 0 for v in simulation.fault_size.values()):
        raise ConfigError(f"{where}.fault_size: a test fault of size 0 shows nothing")
    return simulation


def load_model_config(path, model):
    """Read and check the FDI configuration of ``model`` (path None: every value derived)."""
    data = read_toml(path) if path is not None else {}
    where = str(path) if path is not None else "(defaults)"
    unknown = sorted(set(data) - set(MODEL_CONFIG_TABLES))
    if unknown:
        raise ConfigError(f"{where}: unknown table(s) {unknown}; expected {list(MODEL_CONFIG_TABLES)}")
    for key in MODEL_CONFIG_TABLES:
        if key in data and not isinstance(data[key], dict):
            raise ConfigError(f"{where}: [{key}] must be a table")
    for tab, keys in (("firmware", ("sample_rate_hz",)), ("preprocessing", ("analog_lowpass_hz", "analog_lowpass_q")),
                      ("meta", ("name", "description"))):
        known_keys(data.get(tab, {}), keys, f"{where} [{tab}]")
    fw = data.get("firmware", {})
    rate = sample_rate(fw["sample_rate_hz"], f"{where} [firmware].sample_rate_hz") if "sample_rate_hz" in fw else None
    fdi = parse_fdi(data.get("fdi", {}), f"{where} [fdi]", rate, inhibit_required=False)
    pre = data.get("preprocessing", {})
    if fdi.analog_inputs and not {"analog_lowpass_hz", "analog_lowpass_q"} <= set(pre):
        raise ConfigError(f"{where} [preprocessing]: [fdi].analog_inputs needs analog_lowpass_hz "
                          "and analog_lowpass_q")
    lp = [finite_positive(pre[k], f"{where} [preprocessing].{k}") if k in pre else 0.0
          for k in ("analog_lowpass_hz", "analog_lowpass_q")]
    if rate is not None:
        below_nyquist(lp[0], rate, f"{where} [preprocessing].analog_lowpass_hz")
    params = {str(sym): float(model.parameters[sym].value) for sym in model.symbols
              if model.parameters[sym].value is not None}
    meta = data.get("meta", {})
    return ModelConfig(name=str(meta.get("name", model.name)), path=path if path is not None else where,
                       sample_rate_hz=rate, preprocessing=Preprocessing(lp[0], lp[1], 0.0, 0.0),
                       axes={model.name: params}, fdi=fdi,
                       fixedpoint=parse_fixedpoint(data.get("fixedpoint", {}), f"{where} [fixedpoint]"),
                       simulation=_simulation(data.get("simulation", {}), model, f"{where} [simulation]"))
