"""Built-in synthesis models of one EMA-driven TVC axis (paper Section 4).

* :func:`power_stage` - the closed current loop of Eq. (2) in state space,
  ``x1 = i``, ``x2 = int(i_ref - i) dt``::

      x1' = (-(K_p + R_m) x1 + K_i x2 + K_p (i_ref + f1_PS)) / L_m
      x2' = -x1 + i_ref + f1_PS
      i_meas_1 = x1 + f2_PS,   i_meas_2 = x1

  (Eq. (3) prints ``(-K_p + R_m)``; Eq. (2) implies ``-(K_p + R_m)``.)
* :func:`mechanical` - Eq. (4), ``x = [theta_dot, theta, beta_dot, beta]``,
  with the load/friction torque ``d_load`` on the motor, written from the
  link force ``F = k_s (L_g theta - L_a beta) + d_s (L_g theta_dot - L_a beta_dot)``::

      J_a theta'' = k_t i_ref - b_a theta' - L_g F / eta + d_load
      J_e beta''  = L_a F - b_e beta' - k_e beta

  (so the theta stiffness term is ``-k_s L_g^2/eta``; the paper's print
  drops its sign), augmented (Eq. 12) with the firmware's filtered encoder
  derivative ``theta_dot_f = w_d^2 / (s^2 + (w_d/q_d) s + w_d^2) theta_dot``,
  i.e. ``s w_d^2/(s^2 + (w_d/q_d) s + w_d^2) theta``: the same biquad the
  firmware runs, from the configuration. Outputs
  ``[theta_dot_f + f1_MA, theta, beta + f2_MA, y_a + f3_MA]``, ``y_a = L_g theta``.
* :func:`mechanical_eq15` - the same plant with the outputs of Eq. (15):
  ``[theta_dot_f + f1_MA, beta + f2_MA, y_a + f3_MA]``.
"""
from __future__ import annotations

import math

import sympy as sp

from codegen.c.float32 import c_float, c_identifier
from codegen.config import AXIS_PARAMETERS
from codegen.apps.gimbal import DERIVATIONS
from codegen.discrete.design import design_firmware
from codegen.fdi.model import FDIModel, Parameter, Signal
from codegen.fdi.synthesis import synthesize

s = sp.Symbol("s")
P = {name: sp.Symbol(name, positive=True) for name in AXIS_PARAMETERS}
w_d = sp.Symbol("w_d", positive=True)  # derivative filter cut-off, rad/s
q_d = sp.Symbol("q_d", positive=True)  # derivative filter quality factor

PARAMETER_DESCRIPTIONS = {
    "L_m": "identified current-loop inductance", "R_m": "identified current-loop resistance",
    "K_p": "drive PI proportional gain", "K_i": "drive PI integral gain",
    "k_t": "motor torque constant", "J_a": "motor + screw inertia",
    "b_a": "motor viscous friction", "L_g": "screw transmission ratio", "eta": "screw efficiency",
    "k_s": "EMA/anchorage stiffness", "d_s": "EMA/anchorage damping", "L_a": "lever arm",
    "J_e": "nozzle inertia about the gimbal", "b_e": "gimbal damping", "k_e": "nozzle stiffness",
}


def _parameters(values, names, extra=()):
    out = {}
    for name in names:
        val = None if values is None else values[name]
        out[P[name]] = Parameter(P[name], None if val is None else sp.Rational(repr(float(val))),
                                 AXIS_PARAMETERS[name], PARAMETER_DESCRIPTIONS[name])
    for sym, val, unit, desc in extra:
        out[sym] = Parameter(sym, None if val is None else sp.Rational(repr(float(val))), unit, desc)
    return out


def power_stage(values=None, *, axis=""):
    """Power-stage model (Eqs. 2-3): control i_ref, faults f1_PS (whole unit,
    additive on the current demand) and f2_PS (first current sensor)."""
    L, R, Kp, Ki = (P[n] for n in ("L_m", "R_m", "K_p", "K_i"))
    A = [[-(Kp + R) / L, Ki / L], [-1, 0]]
    Bu = [[Kp / L], [1]]
    Bf = [[Kp / L, 0], [1, 0]]
    C = [[1, 0], [1, 0]]
    Df = [[0, 1], [0, 0]]
    return FDIModel.from_ss(
        A, Bu, None, Bf, C, Df=Df, s=s, name=_name("power_stage", axis),
        description="closed current loop of Eq. (2) with two current sensors",
        states=[Signal("i", "A", "motor current"), Signal("i_int", "A s", "PI integrator state")],
        outputs=[Signal("i_meas_1", "A", "first current sensor"),
                 Signal("i_meas_2", "A", "second current sensor (source of truth)")],
        controls=[Signal("i_ref", "A", "current demand")],
        faults=[Signal("f1_PS", "A", "power unit fault, additive on the current demand"),
                Signal("f2_PS", "A", "first current sensor fault")],
        parameters=_parameters(values, ["L_m", "R_m", "K_p", "K_i"]))


def derivative_filter_tf(w=w_d, q=q_d):
    """theta_dot_f(s) / theta(s) = s w^2 / (s^2 + (w/q) s + w^2) (Eq. 12 form)."""
    return s * w**2 / (s**2 + (w / q) * s + w**2)


def _mechanical(values, derivative_hz, derivative_q, axis, with_theta):
    p = {n: P[n] for n in AXIS_PARAMETERS}
    Ja, ba, Lg, eta, ks, ds, La, Je, be, ke, kt = (p[n] for n in (
        "J_a", "b_a", "L_g", "eta", "k_s", "d_s", "L_a", "J_e", "b_e", "k_e", "k_t"))
    A = [
        [-(ba + ds * Lg**2 / eta) / Ja, -ks * Lg**2 / eta / Ja, Lg * ds * La / eta / Ja,
         Lg * ks * La / eta / Ja, 0, 0],
        [1, 0, 0, 0, 0, 0],
        [ds * La * Lg / Je, ks * La * Lg / Je, -(be + La**2 * ds) / Je, -(ke + La**2 * ks) / Je, 0, 0],
        [0, 0, 1, 0, 0, 0],
        [0, 0, 0, 0, 0, 1],                                  # z1' = z2
        [w_d**2, 0, 0, 0, -w_d**2, -w_d / q_d],              # z2' = w^2 (theta_dot - z1) - (w/q) z2
    ]
    Bu = [[kt / Ja], [0], [0], [0], [0], [0]]
    Bd = [[1 / Ja], [0], [0], [0], [0], [0]]
    Bf = [[0, 0, 0]] * 6
    rows = [([0, 0, 0, 0, 1, 0], [1, 0, 0]),
            ([0, 1, 0, 0, 0, 0], [0, 0, 0]),
            ([0, 0, 0, 1, 0, 0], [0, 1, 0]),
            ([0, Lg, 0, 0, 0, 0], [0, 0, 1])]
    outputs = [Signal("theta_dot_f", "rad/s", "filtered encoder derivative (Eq. 12)",
                      source="theta", source_tf=derivative_filter_tf()),
               Signal("theta", "rad", "motor angle (encoder)"),
               Signal("beta", "rad", "nozzle deflection (IMU)"),
               Signal("y_a", "m", "EMA stroke (potentiometer)")]
    if not with_theta:
        del rows[1], outputs[1]
    C = [r for r, _ in rows]
    Df = [d for _, d in rows]
    wd = 2 * math.pi * derivative_hz if derivative_hz is not None else None
    extra = [(w_d, wd, "rad/s", "encoder-derivative low-pass cut-off (2 pi f)"),
             (q_d, derivative_q, "-", "encoder-derivative low-pass quality factor")]
    return FDIModel.from_ss(
        A, Bu, Bd, Bf, C, Df=Df, s=s,
        name=_name("mechanical" if with_theta else "mechanical_eq15", axis),
        description=("mechanical assembly of Eq. (4) augmented with the filtered derivative "
                     "of Eq. (12)" + ("" if with_theta else ", outputs of Eq. (15)")),
        states=[Signal("theta_dot", "rad/s"), Signal("theta", "rad"), Signal("beta_dot", "rad/s"),
                Signal("beta", "rad"), Signal("z1", "rad/s", "derivative filter state"),
                Signal("z2", "rad/s^2", "derivative filter state")],
        outputs=outputs,
        controls=[Signal("i_ref", "A", "current demand")],
        disturbances=[Signal("d_load", "N m", "friction and vehicle-induced load torque on the motor")],
        faults=[Signal("f1_MA", "rad/s", "fault on the filtered motor speed theta_dot_f"),
                Signal("f2_MA", "rad", "fault on the nozzle angle beta"),
                Signal("f3_MA", "m", "fault on the EMA stroke y_a")],
        parameters=_parameters(values, ["k_t", "J_a", "b_a", "L_g", "eta", "k_s", "d_s",
                                        "L_a", "J_e", "b_e", "k_e"], extra))


def mechanical(values=None, *, derivative_hz=None, derivative_q=None, axis=""):
    """Mechanical assembly, Eq. (4) augmented with Eq. (12)'s filtered derivative."""
    return _mechanical(values, derivative_hz, derivative_q, axis, with_theta=True)


def mechanical_eq15(values=None, *, derivative_hz=None, derivative_q=None, axis=""):
    """Mechanical assembly with the outputs of Eq. (15) (no theta output)."""
    return _mechanical(values, derivative_hz, derivative_q, axis, with_theta=False)


def _name(base, axis):
    return f"{base}_{axis}" if axis else base


#: the built-in model names of the CLI and their constructors
BUILTIN_MODELS = {"power-stage": power_stage, "mechanical": mechanical,
                  "mechanical-eq15": mechanical_eq15}

#: the Fly Safe bank: model name -> spec rows (paper Eqs. 11, 14 rows 2-3, 17)
FLY_SAFE_SPECS = {
    "power-stage": [[1, 0], [0, 1]],
    "mechanical": [[0, 1, 0], [0, 0, 1]],
    "mechanical-eq15": [[0, 1, 1]],
}
FLY_SAFE_NAMES = {
    "power-stage": ["r1_PS", "r2_PS"],
    "mechanical": ["r2_MA", "r3_MA"],
    "mechanical-eq15": ["r1p_MA"],
}


def builtin_model(name, config, axis):
    """A built-in model at one axis's identified parameters from ``config``."""
    ctor = BUILTIN_MODELS[name]
    values = config.axes[axis]
    if name == "power-stage":
        return ctor(values, axis=axis)
    pre = config.preprocessing
    return ctor(values, derivative_hz=pre.encoder_derivative_lowpass_hz,
                derivative_q=pre.encoder_derivative_lowpass_q, axis=axis)


def fly_safe_banks(config, axes=None):
    """The default bank of every axis: ``{axis: {"power_stage": FDIBank,
    "mechanical": FDIBank}}``, the mechanical bank holding r2_MA, r3_MA
    (from the Eq. 12-augmented model) and r1p_MA (Eq. 15 model), as in
    Table 2."""
    out = {}
    for axis in axes or config.axes:
        banks = {name: synthesize(builtin_model(name, config, axis), FLY_SAFE_SPECS[name],
                                  names=FLY_SAFE_NAMES[name]) for name in FLY_SAFE_SPECS}
        out[axis] = {
            "power_stage": banks["power-stage"],
            "mechanical": banks["mechanical"].combine(banks["mechanical-eq15"],
                                                      name=f"mechanical_{axis}"),
        }
    return out


#: placeholder analog conversions of the sketch (volts -> SI), per unit [assumed]
ANALOG_CONVERSION = {"A": (24.0 / 1.65, -24.0), "m": (0.064 / 3.3, -0.032)}
#: the Teensy pin of the first analog reading; the axes' readings follow in order
FIRST_ANALOG_PIN = 14


def sketch_files(ctx, env):
    """``{<name>.ino: text}``: the Teensy 4.1 sketch of the bench (its analog
    pins and the placeholder volts -> SI conversions), from the emitter's
    template variables ``ctx`` and jinja2 environment ``env``."""
    analog = [r for r in ctx["raw_inputs"] if r["analog"]]
    n_axes = len(ctx["axes"])
    raw = [dict(r, pins=[FIRST_ANALOG_PIN + k * len(analog) + analog.index(r) for k in range(n_axes)]
                if r["analog"] else []) for r in ctx["raw_inputs"]]

    def conversion(i):
        return [c_float(ANALOG_CONVERSION.get(r["unit"], (0.0, 0.0))[i] if r["analog"] else 0.0) for r in raw]

    name = c_identifier(ctx["name"]).lower()
    sketch = dict(ctx, raw_inputs=raw, analog_scale=conversion(0), analog_offset=conversion(1), sketch_name=name)
    return {f"{name}.ino": env.get_template("sketch.ino.j2").render(sketch)}


def fly_safe_design(config, settings=None):
    """The Fly Safe firmware design of ``config``: :func:`~codegen.discrete.design.design_firmware`
    of :func:`fly_safe_banks` with the gimbal's input-map derivation (``settings``:
    default the config's ``[fdi]``)."""
    return design_firmware(config, fly_safe_banks(config), settings, derivations=DERIVATIONS)
