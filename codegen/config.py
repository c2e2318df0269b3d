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


class ConfigError(ValueError):
    """A configuration file that cannot be used; the message names file and field."""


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


def _number(table, key, where, positive=True):
    if key not in table:
        raise ConfigError(f"{where}: missing '{key}'")
    val = table[key]
    if isinstance(val, bool) or not isinstance(val, (int, float)):
        raise ConfigError(f"{where}.{key}: {val!r} is not a number")
    if not math.isfinite(val) or (positive and val <= 0):
        raise ConfigError(f"{where}.{key}: {val!r} must be a finite positive number")
    return float(val)


def _table(data, key, where):
    val = data.get(key)
    if not isinstance(val, dict):
        raise ConfigError(f"{where}: missing table [{key}]")
    return val


def load_config(path=None) -> BenchConfig:
    """Read and check a bench configuration (default: the Fly Safe bench)."""
    path = Path(path) if path is not None else DEFAULT_CONFIG
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such configuration file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    where = str(path)
    fw = _table(data, "firmware", where)
    pre = _table(data, "preprocessing", where)
    rate = _number(fw, "sample_rate_hz", f"{where} [firmware]")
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
        axes[axis] = {k: _number(ident, k, loc) for k in AXIS_PARAMETERS}
        if axes[axis]["eta"] > 1:
            raise ConfigError(f"{loc}.eta: efficiency {axes[axis]['eta']} exceeds 1")
    if not axes:
        raise ConfigError(f"{where} [axes]: no axis defined")
    meta = data.get("meta", {})
    return BenchConfig(name=str(meta.get("name", path.stem)), path=path, sample_rate_hz=rate,
                       preprocessing=prep, axes=axes, raw=data)
