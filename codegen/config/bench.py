"""The bench configuration (``configs/*.toml``) as the generator reads it:
firmware rate, preprocessing filters, each TVC axis's identified parameters,
and the typed ``[fdi]``, ``[fixedpoint]`` and ``[frames]`` sections, each
parsed once here. The simulator reads its own tables of the same file itself
(:mod:`sim_harness.sim.config`).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from codegen.config.axes import parse_axes
from codegen.config.fdi import FDISettings, parse_fdi
from codegen.config.fixedpoint import FixedSettings, parse_fixedpoint
from codegen.config.frames import FrameSpec, parse_frames
from codegen.config.values import ConfigError, below_nyquist, finite_positive, read_toml, sample_rate, table

DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "fly_safe.toml"

#: what each optional section carries, for the error when a step needs it
SECTION_HINTS = {"fdi": "thresholds, persistence, input ranges", "fixedpoint": "input LSBs, rounding",
                 "frames": "the CAN and serial layout"}


@dataclass(frozen=True)
class Preprocessing:
    """Firmware preprocessing: biquad low-passes (cut-off in Hz, quality factor)."""

    analog_lowpass_hz: float
    analog_lowpass_q: float
    encoder_derivative_lowpass_hz: float
    encoder_derivative_lowpass_q: float


class Sections:
    """The typed sections a configuration may lack (None when its table is absent)."""

    def required(self, name):
        """Section ``name`` ("fdi", "fixedpoint", "frames"), or a ConfigError naming the missing table."""
        val = getattr(self, name)
        if val is None:
            raise ConfigError(f"{self.path}: missing table [{name}] ({SECTION_HINTS[name]}; "
                              "see configs/fly_safe.toml)")
        return val

    @property
    def sample_time(self):
        return 1.0 / self.sample_rate_hz


@dataclass(frozen=True)
class BenchConfig(Sections):
    """A checked bench configuration. ``raw``: the file as read, for the
    tools that rewrite it (re-identification); no section is parsed from it
    outside :mod:`codegen.config`."""

    name: str
    path: Path
    sample_rate_hz: float
    preprocessing: Preprocessing
    axes: dict  # axis name -> {parameter name: float}
    raw: dict
    fdi: FDISettings | None = None
    fixedpoint: FixedSettings | None = None
    frames: FrameSpec | None = None


def _number(tab, key, where):
    if key not in tab:
        raise ConfigError(f"{where}: missing '{key}'")
    return finite_positive(tab[key], f"{where}.{key}")


def load_config(path=None) -> BenchConfig:
    """Read and check a bench configuration (default: the Fly Safe bench)."""
    path = Path(path) if path is not None else DEFAULT_CONFIG
    return parse_config(read_toml(path), path)


def parse_config(data, path) -> BenchConfig:
    """Check the parsed TOML ``data`` of the bench configuration at ``path``
    (named in every error): the one parse a caller made serves every section."""
    path = Path(path)
    where = str(path)
    fw = table(data, "firmware", where)
    pre = table(data, "preprocessing", where)
    if "sample_rate_hz" not in fw:
        raise ConfigError(f"{where} [firmware]: missing 'sample_rate_hz'")
    rate = sample_rate(fw["sample_rate_hz"], f"{where} [firmware].sample_rate_hz")
    prep = Preprocessing(*(_number(pre, k, f"{where} [preprocessing]") for k in (
        "analog_lowpass_hz", "analog_lowpass_q",
        "encoder_derivative_lowpass_hz", "encoder_derivative_lowpass_q")))
    for k in ("analog_lowpass_hz", "encoder_derivative_lowpass_hz"):
        below_nyquist(getattr(prep, k), rate, f"{where} [preprocessing].{k}")
    axes = parse_axes(data, where)
    meta = data.get("meta", {})
    sensors = data.get("sensors", {})
    return BenchConfig(
        name=str(meta.get("name", path.stem)), path=path, sample_rate_hz=rate, preprocessing=prep, axes=axes,
        raw=data,
        fdi=parse_fdi(data["fdi"], f"{where} [fdi]", rate) if "fdi" in data else None,
        fixedpoint=(parse_fixedpoint(data["fixedpoint"], f"{where} [fixedpoint]",
                                     sensors if isinstance(sensors, dict) else {})
                    if "fixedpoint" in data else None),
        frames=parse_frames(data, where) if "frames" in data else None)
