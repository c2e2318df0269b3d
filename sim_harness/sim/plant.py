"""The true bench plant: kernel parameter vectors from a configuration,
state initialisation, and numerical linearisation.

Physics (per axis k, SI units; the kernel ``kernel.c`` implements it):

* winding      ``L di/dt = v - R i - k_b theta_dot``
* drive        ``v = sat_V(K_p e + K_i int e)``, ``e = i_target - i_f``,
               ``di_f/dt = w_f (i - i_f)`` (current-sense filter),
               ``i_target = sat_I(K_v (omega_cmd - theta_dot) + K_vi int(.))``
* spring       ``F = k_s (L_g theta - s(beta)) + d_s (L_g theta_dot - ds/dt)``
* motor        ``J_a theta_ddot = k_t i - T_fric - L_g F eff + d_motor``
* nozzle       ``J_e beta_ddot = sum_j F_j ds_j/dbeta - b_e beta_dot - m g l sin(.) + d_nozzle``
* friction     elasto-plastic element: presliding spring ``sigma0 = T_s/z_pre``
               bounded by the Stribeck curve ``T_c + (T_s - T_c) exp(-(w/w_s)^2)``,
               plus viscous ``b_a theta_dot``
* geometry     exact two-angle gimbal: ``s_k(beta_p, beta_y)``; at zero
               deflection ``ds_k/dbeta_k = L_a`` and the cross terms vanish.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_harness.sim import kernel as _kernel
from sim_harness.sim.config import Config
from sim_harness.sim.errors import ConfigError

MODES = {"position": 0, "current": 1}
LIMIT_ACTIONS = {"hold": 0, "disable": 1}


@dataclass(frozen=True)
class Timing:
    """Fixed schedule: firmware tick ``Ts``, log period, RK4 step ``dt``."""

    Ts: float
    log_period: float
    rows_per_tick: int
    substeps_per_row: int

    @property
    def dt(self) -> float:
        return self.log_period / self.substeps_per_row


def timing(cfg: Config) -> Timing:
    Ts = cfg.sample_period
    lp = cfg.log_period
    rpt = round(Ts / lp)
    if rpt < 1 or abs(rpt * lp - Ts) > 1e-12:
        raise ConfigError(cfg.path, "firmware.log_period_s", "must divide the firmware sample period")
    sub_tick = cfg.get("simulator.substeps_per_ms", int) * Ts / 1e-3
    spr = round(sub_tick / rpt)
    if spr < 1 or abs(spr * rpt - sub_tick) > 1e-9:
        raise ConfigError(cfg.path, "simulator.substeps_per_ms",
                          f"must give a whole number of RK4 steps per log row ({rpt} rows per tick)")
    return Timing(Ts, lp, rpt, spr)


def counts_per_rad(cfg: Config) -> float:
    return cfg.get("sensors.encoder_counts_per_rev", int) / (2 * math.pi)


def actuator_points(cfg: Config, axis: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Nozzle attach point (nozzle frame) and vehicle anchor (m).

    Pitch acts in the x-z plane at +x, yaw in the y-z plane at -y, both at
    ``h`` below the gimbal with neutral length ``l0``; signs are chosen so
    that a positive deflection extends the actuator (``ds/dbeta = +L_a``).
    """
    L_a = cfg.bench(axis, "L_a")
    h = cfg.get("simulator.gimbal.attach_below_gimbal_m")
    l0 = cfg.get("simulator.gimbal.actuator_length_m")
    attach = (L_a, 0.0, -h) if axis == "pitch" else (0.0, -L_a, -h)
    return attach, (attach[0], attach[1], -h + l0)


def axis_parameters(cfg: Config, axis: str, mode: str = "position") -> dict:
    """Name -> value for one axis, in the kernel's units (N m for friction)."""
    b = lambda n: cfg.bench(axis, n)
    k_t = b("k_t")
    T_s = b("friction_static_a") * k_t
    T_c = b("friction_coulomb_a") * k_t
    if T_c > T_s:
        raise ConfigError(cfg.path, f"axes.{axis}.bench.friction_coulomb_a", "must not exceed friction_static_a")
    sigma0 = T_s / b("friction_presliding_rad") if T_s > 0 else 0.0
    sigma1 = 2 * b("friction_presliding_damping") * math.sqrt(sigma0 * b("J_a"))
    attach, anchor = actuator_points(cfg, axis)
    omega_max = cfg.get("simulator.drive.max_speed_rad_s")
    levels = cfg.get("simulator.position_loop.pwm_levels", int)
    action = cfg.get("simulator.limit_switches.action", str)
    if action not in LIMIT_ACTIONS:
        raise ConfigError(cfg.path, "simulator.limit_switches.action", f"must be one of {sorted(LIMIT_ACTIONS)}")
    if mode not in MODES:
        raise ValueError(f"mode must be one of {sorted(MODES)}")
    p = {n: b(n) for n in ("R", "L", "k_t", "k_b", "J_a", "b_a", "L_g", "eta", "k_s", "d_s", "J_e", "b_e")}
    p.update(
        fric_static=T_s, fric_coulomb=T_c, fric_stribeck_speed=b("friction_stribeck_speed"),
        fric_sigma0=sigma0, fric_sigma1=sigma1,
        attach_x=attach[0], attach_y=attach[1], attach_z=attach[2],
        anchor_x=anchor[0], anchor_y=anchor[1], anchor_z=anchor[2],
        cur_kp=cfg.get("simulator.drive.current_kp"), cur_ki=cfg.get("simulator.drive.current_ki"),
        cur_filter_w=cfg.get("simulator.drive.current_sense_filter_rad_s"),
        v_supply=cfg.get("simulator.drive.supply_voltage_v"),
        i_max=cfg.get("simulator.drive.current_limit_a"),
        vel_kp=cfg.get("simulator.drive.velocity_kp"), vel_ki=cfg.get("simulator.drive.velocity_ki"),
        omega_max=omega_max,
        pos_kp=cfg.get("simulator.position_loop.kp_per_s"),
        pos_ff=cfg.get("simulator.position_loop.velocity_feedforward"),
        omega_cmd_step=2 * omega_max / levels if levels > 0 else 0.0,
        counts_per_rad=counts_per_rad(cfg),
        count_phase=cfg.get("sensors.encoder.phase_counts"),
        limit_angle=math.radians(cfg.get("simulator.limit_switches.angle_deg")),
        limit_action=LIMIT_ACTIONS[action], mode=MODES[mode],
    )
    for name in ("R", "L", "J_a", "J_e", "k_s", "L_g", "eta"):
        if p[name] <= 0:
            raise ConfigError(cfg.path, f"axes.{axis}.bench.{name}", "must be positive")
    if not 0 < p["eta"] <= 1:
        raise ConfigError(cfg.path, f"axes.{axis}.bench.eta", "must be in (0, 1]")
    return p


def global_parameters(cfg: Config) -> dict:
    t = timing(cfg)
    return dict(
        gravity_torque=cfg.get("simulator.gimbal.engine_mass_kg") * cfg.get("simulator.gimbal.gravity_m_s2")
        * cfg.get("simulator.gimbal.cog_distance_m"),
        eta_power_eps=cfg.get("simulator.efficiency_power_eps_w"),
        dt=t.dt, substeps_per_row=t.substeps_per_row, rows_per_tick=t.rows_per_tick,
    )


@dataclass
class PlantModel:
    """Packed kernel parameters for both axes, plus the kernel binding."""

    cfg: Config
    P: np.ndarray
    G: np.ndarray
    kernel: _kernel.Kernel
    timing: Timing

    @property
    def n_states(self) -> int:
        return len(self.kernel.cont_states)

    def state_index(self, axis: str, name: str) -> int:
        return self.cfg.axes.index(axis) * self.n_states + self.kernel.cont_states.index(name)

    def axis_param(self, axis: str, name: str) -> float:
        return float(self.P[self.cfg.axes.index(axis), self.kernel.axis_params.index(name)])

    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Rest at zero deflection, all integrators and friction relaxed."""
        xc = np.zeros((len(self.cfg.axes), self.n_states))
        xd = np.zeros((len(self.cfg.axes), len(self.kernel.disc_states)))
        return xc, xd

    def inputs(self, omega_cmd=(0.0, 0.0), i_demand=(0.0, 0.0), d_motor=(0.0, 0.0),
               d_nozzle=(0.0, 0.0), tripped=(0, 0)) -> np.ndarray:
        """Flat input vector for :meth:`derivative` (no faults)."""
        w = self.kernel.input_width
        u = np.zeros(len(self.cfg.axes) * w)
        for k in range(len(self.cfg.axes)):
            u[k * w:k * w + 5] = (omega_cmd[k], i_demand[k], d_motor[k], d_nozzle[k], tripped[k])
        return u

    def derivative(self, x, u):
        """``dx/dt`` (flat, 2 x n_states) and aux outputs per axis
        ``(i_cmd, i_target, voltage, force, stroke, friction)``."""
        return self.kernel.derivative(self.P, self.G, x, u)

    def strokes(self, beta):
        """Geometric strokes and Jacobian for deflections ``beta`` (n, 2) rad."""
        return self.kernel.geometry(self.P, self.G, beta)

    def linearise(self, x0, u0, input_index: list[int], eps: float = 1e-6):
        """Central-difference Jacobians ``A = df/dx``, ``B = df/du[input_index]``."""
        x0 = np.asarray(x0, float)
        u0 = np.asarray(u0, float)
        n = x0.size
        A = np.empty((n, n))
        B = np.empty((n, len(input_index)))
        for j in range(n):
            h = eps * max(1.0, abs(x0[j]))
            xp, xm = x0.copy(), x0.copy()
            xp[j] += h
            xm[j] -= h
            A[:, j] = (self.derivative(xp, u0)[0] - self.derivative(xm, u0)[0]) / (2 * h)
        for c, j in enumerate(input_index):
            h = eps * max(1.0, abs(u0[j]))
            up, um = u0.copy(), u0.copy()
            up[j] += h
            um[j] -= h
            B[:, c] = (self.derivative(x0, up)[0] - self.derivative(x0, um)[0]) / (2 * h)
        return A, B


def build_plant(cfg: Config, modes: dict | None = None) -> PlantModel:
    """Pack the kernel parameters; ``modes`` maps axis -> "position"|"current"."""
    modes = modes or {}
    k = _kernel.load()
    P = k.pack_axis_params([axis_parameters(cfg, a, modes.get(a, "position")) for a in cfg.axes])
    G = k.pack_global_params(global_parameters(cfg))
    return PlantModel(cfg, P, G, k, timing(cfg))
