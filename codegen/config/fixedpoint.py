"""``[fixedpoint]``: what the q31 realisation may do (codegen.discrete.qformats).

``rounding`` of the post-shifts, ``headroom_bits`` above every worst-case
signal bound, ``pole_margin`` (fraction of a pole's distance to the unit
circle its quantisation may move it), ``extended_noise_gain`` (the
``||1/A||_1`` above which a section takes the 32x64 kernel) and each raw
input's LSB (SI per integer code), checked against the ADC and encoder
resolutions of the bench's ``[sensors]`` where they imply it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from codegen.config.values import ConfigError, count, finite_number, finite_positive, known_keys

ROUNDING = ("nearest", "floor")
FIXEDPOINT_KEYS = ("rounding", "headroom_bits", "pole_margin", "extended_noise_gain", "inputs")
#: raw input -> the ``[sensors]`` resolution its LSB follows (the Fly Safe readings)
SENSOR_SOURCES = {"i_ref": "current", "i_meas_1": "current", "theta": "encoder", "y_a": "potentiometer"}


@dataclass(frozen=True)
class FixedSettings:
    """``[fixedpoint]``: rounding, headroom (bits), pole margin (fraction),
    32x64 threshold on ``||1/A||_1``, LSB (SI per code) of each raw input."""

    rounding: str
    headroom_bits: int
    pole_margin: float
    extended_noise_gain: float
    lsb: dict


def sensor_lsb(sensors):
    """LSB (SI per code) implied by the simulator's ``[sensors]`` table:
    ADC ``2 full_scale / 2^bits``, encoder ``2 pi / counts_per_rev``."""
    out = {}
    try:
        if "current" in sensors:
            out["current"] = 2 * float(sensors["current"]["adc_range_a"]) / 2 ** int(sensors["current"]["adc_bits"])
        if "encoder_counts_per_rev" in sensors:
            out["encoder"] = 2 * math.pi / int(sensors["encoder_counts_per_rev"])
        if "potentiometer" in sensors and "potentiometer_travel_m" in sensors:
            out["potentiometer"] = (2 * float(sensors["potentiometer_travel_m"])
                                    / 2 ** int(sensors["potentiometer"]["adc_bits"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"[sensors]: cannot read the resolution the LSBs are checked against ({exc!r})") from None
    return out


def parse_fixedpoint(fx, where, sensors=None):
    """The :class:`FixedSettings` of a ``[fixedpoint]`` table (``where``: "file
    [fixedpoint]"); ``sensors``: the bench's ``[sensors]`` table, or None."""
    if not isinstance(fx, dict):
        raise ConfigError(f"{where}: expected a table")
    known_keys(fx, FIXEDPOINT_KEYS, where)
    rounding = fx.get("rounding", "nearest")
    if rounding not in ROUNDING:
        raise ConfigError(f"{where}.rounding: {rounding!r}; choose one of {list(ROUNDING)}")
    head = count(fx.get("headroom_bits", 1), f"{where}.headroom_bits", 0, 8)
    margin = finite_number(fx.get("pole_margin", 0.5), f"{where}.pole_margin")
    if not 0 < margin < 1:
        raise ConfigError(f"{where}.pole_margin: {margin!r} must be in (0, 1)")
    gain = finite_number(fx.get("extended_noise_gain", 16.0), f"{where}.extended_noise_gain")
    if not gain >= 1:
        raise ConfigError(f"{where}.extended_noise_gain: {gain!r} must be >= 1")
    expected = sensor_lsb(sensors or {})
    lsb = {}
    inputs = fx.get("inputs") or {}
    if not isinstance(inputs, dict):
        raise ConfigError(f"{where}.inputs: expected a table of readings to LSBs (SI per code)")
    for name, val in inputs.items():
        lsb[name] = finite_positive(val, f"{where}.inputs.{name}")
        src = SENSOR_SOURCES.get(name)
        if src in expected and not math.isclose(lsb[name], expected[src], rel_tol=1e-12):
            raise ConfigError(f"{where}.inputs.{name}: LSB {val!r} disagrees with [sensors] "
                              f"({expected[src]!r} from the {src} resolution)")
    return FixedSettings(rounding, head, margin, gain, lsb)
