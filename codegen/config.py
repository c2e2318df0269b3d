"""The bench configuration (``configs/*.toml``) as the generator reads it:
firmware rate, preprocessing filters, and each TVC axis's identified
parameters. The simulator reads its own tables of the same file itself.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / "configs" / "fly_safe.toml"

#: identified parameters every axis must give, with their SI units
AXIS_PARAMETERS = {
    "L_m": "H", "R_m": "Ohm", "K_p": "V/A", "K_i": "V/(A s)",
    "k_t": "N m/A", "J_a": "kg m^2", "b_a": "N m s/rad", "L_g": "m/rad", "eta": "-",
    "k_s": "N/m", "d_s": "N s/m", "L_a": "m", "J_e": "kg m^2", "b_e": "N m s/rad",
    "k_e": "N m/rad",
}


#: magnitudes a physical parameter may have (SI): beyond them the synthesis's
#: float64 evaluation overflows or loses every digit (1e300, 1e-300)
MAGNITUDE_RANGE = (1e-12, 1e12)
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


@dataclass(frozen=True)
class Preprocessing:
    """Firmware preprocessing: biquad low-passes (cut-off in Hz, quality factor)."""

    analog_lowpass_hz: float
    analog_lowpass_q: float
    encoder_derivative_lowpass_hz: float
    encoder_derivative_lowpass_q: float


@dataclass(frozen=True)
class BenchConfig:
    name: str
    path: Path
    sample_rate_hz: float
    preprocessing: Preprocessing
    axes: dict  # axis name -> {parameter name: float}
    raw: dict

    @property
    def sample_time(self):
        return 1.0 / self.sample_rate_hz


def _number(table, key, where, magnitude=None):
    if key not in table:
        raise ConfigError(f"{where}: missing '{key}'")
    return finite_positive(table[key], f"{where}.{key}", magnitude)


def _table(data, key, where):
    val = data.get(key)
    if not isinstance(val, dict):
        raise ConfigError(f"{where}: missing table [{key}]")
    return val


def load_config(path=None) -> BenchConfig:
    """Read and check a bench configuration (default: the Fly Safe bench)."""
    path = Path(path) if path is not None else DEFAULT_CONFIG
    data = _read_toml(path)
    where = str(path)
    fw = _table(data, "firmware", where)
    pre = _table(data, "preprocessing", where)
    rate = _number(fw, "sample_rate_hz", f"{where} [firmware]")
    if rate > MAX_SAMPLE_RATE_HZ:
        raise ConfigError(f"{where} [firmware].sample_rate_hz: {rate:g} Hz exceeds the supported "
                          f"maximum {MAX_SAMPLE_RATE_HZ:g} Hz")
    prep = Preprocessing(*(_number(pre, k, f"{where} [preprocessing]") for k in (
        "analog_lowpass_hz", "analog_lowpass_q",
        "encoder_derivative_lowpass_hz", "encoder_derivative_lowpass_q")))
    for k in ("analog_lowpass_hz", "encoder_derivative_lowpass_hz"):
        if getattr(prep, k) >= rate / 2:
            raise ConfigError(f"{where} [preprocessing].{k}: {getattr(prep, k)} Hz is not "
                              f"below the Nyquist frequency {rate / 2} Hz")
    axes_tab = _table(data, "axes", where)
    axes = {}
    for axis, tab in axes_tab.items():
        ident = tab.get("identified") if isinstance(tab, dict) else None
        if not isinstance(ident, dict):
            raise ConfigError(f"{where} [axes.{axis}]: missing table [axes.{axis}.identified]")
        loc = f"{where} [axes.{axis}.identified]"
        unknown = sorted(set(ident) - set(AXIS_PARAMETERS))
        if unknown:
            raise ConfigError(f"{loc}: unknown parameter(s) {unknown}; "
                              f"expected {sorted(AXIS_PARAMETERS)}")
        axes[axis] = {k: _number(ident, k, loc, MAGNITUDE_RANGE) for k in AXIS_PARAMETERS}
        if axes[axis]["eta"] > 1:
            raise ConfigError(f"{loc}.eta: efficiency {axes[axis]['eta']} exceeds 1")
    if not axes:
        raise ConfigError(f"{where} [axes]: no axis defined")
    meta = data.get("meta", {})
    return BenchConfig(name=str(meta.get("name", path.stem)), path=path, sample_rate_hz=rate,
                       preprocessing=prep, axes=axes, raw=data)


# --- the FDI configuration of a user's model (``tvcfdi generate --config``) -------------

#: tables an FDI configuration may have (docs/generate.md)
MODEL_CONFIG_TABLES = ("meta", "firmware", "preprocessing", "fdi", "fixedpoint", "simulation")


@dataclass(frozen=True)
class SimulationSettings:
    """``[simulation]``: the linear simulation of the model that verifies the
    generated C and, without configured thresholds, sizes them.

    ``duration_s``/``sample_rate_hz``: None = derived from the model's
    dynamics; ``amplitude``: peak of each control/disturbance's multisine
    (SI, default 1); ``fault_size``: each fault's test step (SI; default: sized
    by ``tvcfdi generate``'s rule, docs/generate.md);
    ``noise_sigma``: standard deviation of each noise input (SI, default 0)."""

    duration_s: float | None
    seed: int
    amplitude: dict
    fault_size: dict
    noise_sigma: dict


@dataclass(frozen=True)
class ModelConfig:
    """A user's model configuration in the shape :func:`design_firmware` reads
    (``name``, ``path``, ``sample_rate_hz``, ``preprocessing``, ``axes``,
    ``raw``) plus its ``simulation`` section; what the file leaves out
    ``tvcfdi generate`` derives by stated rules."""

    name: str
    path: Path | str
    sample_rate_hz: float | None
    preprocessing: Preprocessing
    axes: dict
    raw: dict
    simulation: SimulationSettings

    @property
    def sample_time(self):
        return 1.0 / self.sample_rate_hz


def _read_toml(path):
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such configuration file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a UTF-8 text file (byte {exc.start}); a configuration is TOML") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, not a configuration file") from None


def _signal_numbers(tab, names, where, role, positive):
    """``{signal: value}`` of a ``[simulation.<role>]`` table, names checked."""
    if not isinstance(tab, dict):
        raise ConfigError(f"{where}: expected a table of {role} names to numbers")
    unknown = sorted(set(tab) - set(names))
    if unknown:
        raise ConfigError(f"{where}: {unknown} are not {role} of the model; its {role}: {list(names)}")
    return {k: finite_number(v, f"{where}.{k}", positive=positive) for k, v in tab.items()}


def load_model_config(path, model):
    """Read and check the FDI configuration of ``model`` (None: every value derived).

    Same tables as the bench configuration where they mean the same:
    ``[firmware] sample_rate_hz``, ``[preprocessing] analog_lowpass_hz/q``,
    ``[fdi]`` (as docs/codegen.md), ``[fixedpoint]``; plus ``[simulation]``."""
    data = _read_toml(path) if path is not None else {}
    where = str(path) if path is not None else "(defaults)"
    unknown = sorted(set(data) - set(MODEL_CONFIG_TABLES))
    if unknown:
        raise ConfigError(f"{where}: unknown table(s) {unknown}; expected {list(MODEL_CONFIG_TABLES)}")
    for key in MODEL_CONFIG_TABLES:
        if key in data and not isinstance(data[key], dict):
            raise ConfigError(f"{where}: [{key}] must be a table")
    for table, keys in (("firmware", ("sample_rate_hz",)), ("preprocessing", ("analog_lowpass_hz", "analog_lowpass_q")),
                        ("meta", ("name", "description"))):
        extra = sorted(set(data.get(table, {})) - set(keys))
        if extra:
            raise ConfigError(f"{where} [{table}]: unknown key(s) {extra}; expected {list(keys)}")
    fw = data.get("firmware", {})
    rate = None
    if "sample_rate_hz" in fw:
        rate = finite_positive(fw["sample_rate_hz"], f"{where} [firmware].sample_rate_hz")
        if rate > MAX_SAMPLE_RATE_HZ:
            raise ConfigError(f"{where} [firmware].sample_rate_hz: {rate:g} Hz exceeds the supported "
                              f"maximum {MAX_SAMPLE_RATE_HZ:g} Hz")
    fdi = dict(data.get("fdi", {}))
    pre = data.get("preprocessing", {})
    if fdi.get("analog_inputs") and not {"analog_lowpass_hz", "analog_lowpass_q"} <= set(pre):
        raise ConfigError(f"{where} [preprocessing]: [fdi].analog_inputs needs analog_lowpass_hz "
                          "and analog_lowpass_q")
    lp = [finite_positive(pre[k], f"{where} [preprocessing].{k}") if k in pre else 0.0
          for k in ("analog_lowpass_hz", "analog_lowpass_q")]
    if rate is not None and lp[0] >= rate / 2:
        raise ConfigError(f"{where} [preprocessing].analog_lowpass_hz: {lp[0]} Hz is not below the "
                          f"Nyquist frequency {rate / 2} Hz")
    sim = data.get("simulation", {})
    sloc = f"{where} [simulation]"
    known = {"duration_s", "seed", "amplitude", "fault_size", "noise_sigma"}
    if set(sim) - known:
        raise ConfigError(f"{sloc}: unknown key(s) {sorted(set(sim) - known)}; expected {sorted(known)}")
    seed = sim.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"{sloc}.seed: {seed!r} must be a non-negative integer")
    excited = [s.name for s in model.controls + model.disturbances]
    simulation = SimulationSettings(
        finite_positive(sim["duration_s"], f"{sloc}.duration_s") if "duration_s" in sim else None, seed,
        _signal_numbers(sim.get("amplitude", {}), excited, f"{sloc}.amplitude",
                        "controls or disturbances", False),
        _signal_numbers(sim.get("fault_size", {}), model.fault_names, f"{sloc}.fault_size", "faults", False),
        _signal_numbers(sim.get("noise_sigma", {}), model.noise_names, f"{sloc}.noise_sigma", "noise inputs",
                        False))
    if any(v < 0 for v in simulation.amplitude.values()):
        raise ConfigError(f"{sloc}.amplitude: a peak must not be negative")
    if any(v < 0 for v in simulation.noise_sigma.values()):
        raise ConfigError(f"{sloc}.noise_sigma: a standard deviation must not be negative")
    if any(v == 0 for v in simulation.fault_size.values()):
        raise ConfigError(f"{sloc}.fault_size: a test fault of size 0 shows nothing")
    params = {str(sym): float(model.parameters[sym].value) for sym in model.symbols
              if model.parameters[sym].value is not None}
    meta = data.get("meta", {})
    return ModelConfig(name=str(meta.get("name", model.name)), path=path if path is not None else where,
                       sample_rate_hz=rate, preprocessing=Preprocessing(lp[0], lp[1], 0.0, 0.0),
                       axes={model.name: params}, raw=dict(data, fdi=fdi), simulation=simulation)
