"""``[axes.<axis>.identified]``: each TVC axis's identified physical parameters (SI)."""
from __future__ import annotations

from codegen.config.values import ConfigError, finite_positive, table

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


def parse_axes(data, where):
    """``{axis: {parameter: float}}`` of the ``[axes]`` table, in file order:
    every parameter of :data:`AXIS_PARAMETERS` given, positive, in
    :data:`MAGNITUDE_RANGE`; the efficiency ``eta`` at most 1."""
    axes = {}
    for axis, tab in table(data, "axes", where).items():
        ident = tab.get("identified") if isinstance(tab, dict) else None
        if not isinstance(ident, dict):
            raise ConfigError(f"{where} [axes.{axis}]: missing table [axes.{axis}.identified]")
        loc = f"{where} [axes.{axis}.identified]"
        unknown = sorted(set(ident) - set(AXIS_PARAMETERS))
        if unknown:
            raise ConfigError(f"{loc}: unknown parameter(s) {unknown}; expected {sorted(AXIS_PARAMETERS)}")
        missing = [k for k in AXIS_PARAMETERS if k not in ident]
        if missing:
            raise ConfigError(f"{loc}: missing '{missing[0]}'")
        axes[axis] = {k: finite_positive(ident[k], f"{loc}.{k}", MAGNITUDE_RANGE) for k in AXIS_PARAMETERS}
        if axes[axis]["eta"] > 1:
            raise ConfigError(f"{loc}.eta: efficiency {axes[axis]['eta']} exceeds 1")
    if not axes:
        raise ConfigError(f"{where} [axes]: no axis defined")
    return axes
