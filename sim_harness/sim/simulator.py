"""``simulate()``: one run of the bench twin, from profile to log.

Pipeline: profile -> tick set-points -> seeded disturbances and fault
channels -> compiled plant + drive + Teensy loop (``kernel.c``, in chunks,
with a progress bar) -> sensor models -> virtual faults -> 1 kHz firmware
chain -> :class:`~sim_harness.sim.log.SimLog`.
"""
from __future__ import annotations

import math
import warnings
import zlib

import numpy as np

from sim_harness.sim import disturbances
from sim_harness.sim import faults as faults_mod
from sim_harness.sim import sensors, teensy_chain
from sim_harness.sim.config import Config, load_config
from sim_harness.sim.faults import Scenario, load_scenario
from sim_harness.sim.log import SimLog
from sim_harness.sim.plant import build_plant
from sim_harness.sim.profiles import Profile, make_profile


def rng_factory(seed: int):
    """Independent, reproducible generator per named noise source."""
    return lambda name: np.random.default_rng([int(seed), zlib.crc32(name.encode())])


def simulate(config=None, experiment: "str | Profile | None" = None, scenario=None, seed: int = 0,
             duration: float | None = None, progress: bool | None = None, overrides: dict | None = None,
             profile_params: dict | None = None, axes=None, chunk_s: float = 5.0) -> SimLog:
    """Simulate the bench and return its log.

    Parameters
    ----------
    config : path, :class:`Config`, dict or None (built-in Fly Safe file)
    experiment : "step" | "sine" | "mission" | "current_step" | "current_ramp",
        a CSV profile path, or a :class:`Profile`.  Default: the scenario's
        experiment, else "sine".
    scenario : scenario TOML path, :class:`Scenario`, dict or None (fault-free)
    seed : seeds every noise source, disturbance and noise-type fault
    duration : s; default the experiment's (or scenario's) own
    progress : show a tqdm bar (default: only for runs over 60 s)
    overrides : dotted config overrides, e.g. ``{"simulator.disturbances.enabled": False}``
    profile_params : keyword parameters of the experiment generator
    axes : axes the experiment moves (default ``("pitch",)``)
    """
    cfg = load_config(config, overrides)
    scen: Scenario | None = load_scenario(scenario, cfg.axes) if scenario is not None else None
    if experiment is None:
        experiment = (scen.experiment if scen and scen.experiment else "sine")
    if duration is None and scen is not None:
        duration = scen.duration
    if isinstance(experiment, Profile):
        prof = experiment
    else:
        prof = make_profile(experiment, cfg.sample_period, duration, axes=tuple(axes or ("pitch",)),
                            all_axes=cfg.axes, **(profile_params or {}))
    if scen is not None:
        _warn_late_faults(scen, prof.time.size * cfg.sample_period)
    modes = {a: prof.kind for a in cfg.axes}
    plant = build_plant(cfg, modes)
    tm = plant.timing
    rng_for = rng_factory(seed)

    n_ticks = prof.time.size
    n_rows = n_ticks * tm.rows_per_tick
    t_rows = np.arange(n_rows) * tm.log_period
    cmd = (teensy_chain.setpoint_counts(cfg, plant, prof.values) if prof.kind == "position"
           else np.stack([prof.values[a] for a in cfg.axes], axis=1))
    cmd = np.ascontiguousarray(cmd, float)
    dist = np.ascontiguousarray(disturbances.torques(cfg, t_rows, rng_for, scen.disturbances if scen else None))
    chans = faults_mod.channels(scen, t_rows, tm.log_period, seed)
    mode = scen.mode if scen else "virtual"
    cpr = plant.axis_param(cfg.axes[0], "counts_per_rad")
    kfaults = _kernel_fault_array(plant, chans, n_rows, mode, cpr)

    out = _run_kernel(plant, cmd, dist, kfaults, n_ticks, progress, chunk_s)
    cols = _assemble(cfg, plant, prof, cmd, dist, out, chans, mode, t_rows, rng_for)
    meta = {
        "config": cfg.path, "config_name": cfg.get("meta.name", str, "?"), "experiment": prof.name,
        "profile_kind": prof.kind, "profile_params": _jsonable(prof.params), "scenario": scen.name if scen else None,
        "scenario_path": scen.path if scen else None, "fault_mode": mode, "seed": int(seed),
        "duration_s": n_ticks * tm.Ts, "sample_period_s": tm.Ts, "log_period_s": tm.log_period,
        "axes": list(cfg.axes),
        "L_g": {a: cfg.identified(a, "L_g") for a in cfg.axes},
        "faults": [vars(f) | {"stop_s": (f.stop_s if math.isfinite(f.stop_s) else None)}
                   for f in (scen.faults if scen else ())],
    }
    return SimLog(cols, meta)


def _warn_late_faults(scen: Scenario, end_s: float) -> None:
    """Warn of each fault that starts at or after the run's end (``end_s``, s):
    legal, but it is never injected, so the run is silently fault-free."""
    for i, f in enumerate(scen.faults):
        if f.start_s >= end_s:
            warnings.warn(f"{scen.path}: fault[{i}] ({f.axis} {f.signal}) starts at {f.start_s:g} s, at or "
                          f"after the end of the run ({end_s:g} s): it is never injected", stacklevel=3)


def _jsonable(d: dict) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


def _kernel_fault_array(plant, chans: dict, n_rows: int, mode: str, cpr: float) -> np.ndarray:
    """(n_rows, n_axes, 3*NF) offsets/scales/holds for the loops (physical mode only)."""
    names = plant.kernel.fault_channels
    arr = np.zeros((n_rows, len(plant.cfg.axes), 3 * len(names)))
    if mode != "physical":
        return arr
    for (axis, signal), ch in chans.items():
        kname = faults_mod.PHYSICAL_CHANNELS.get(signal)
        if kname is None:
            continue
        k, j = plant.cfg.axes.index(axis), names.index(kname)
        arr[:, k, 3 * j] = ch.offset * (cpr if signal == "theta" else 1.0)
        arr[:, k, 3 * j + 1] = ch.scale
        arr[:, k, 3 * j + 2] = ch.hold
    return arr


def _run_kernel(plant, cmd, dist, kfaults, n_ticks: int, progress, chunk_s: float) -> np.ndarray:
    tm = plant.timing
    k = plant.kernel
    n_ax = len(plant.cfg.axes)
    out = np.empty((n_ax, len(k.outputs), n_ticks * tm.rows_per_tick))
    xc, xd = plant.initial_state()
    chunk = max(1, int(round(chunk_s / tm.Ts)))
    if progress is None:
        progress = n_ticks * tm.Ts > 60.0
    bar = None
    try:
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=round(n_ticks * tm.Ts, 3), unit="sim-s", desc="simulate", leave=False)
        for k0 in range(0, n_ticks, chunk):
            k1 = min(n_ticks, k0 + chunk)
            r0, r1 = k0 * tm.rows_per_tick, k1 * tm.rows_per_tick
            k.run(plant.P, plant.G, cmd[k0:k1], dist[r0:r1], kfaults[r0:r1], xc, xd, out, r0)
            if bar is not None:
                bar.update(round((k1 - k0) * tm.Ts, 3))
    finally:                        # also on Ctrl-C: the bar's line is cleared before any message
        if bar is not None:
            bar.close()
    return out  # (axis, output, row): contiguous columns


def _hold_ticks(x_ticks: np.ndarray, rpt: int) -> np.ndarray:
    return np.repeat(x_ticks, rpt, axis=0)


def _assemble(cfg: Config, plant, prof, cmd, dist, out, chans, mode, t_rows, rng_for) -> dict:
    tm = plant.timing
    rpt = tm.rows_per_tick
    O = {n: j for j, n in enumerate(plant.kernel.outputs)}
    cols: dict = {"time": t_rows, "tick": (np.arange(t_rows.size) % rpt == 0)}
    beta_true = out[:, O["beta"], :].T
    cur = lambda n: cfg.get(f"sensors.current.{n}", int if n == "adc_bits" else float)
    pot = lambda n: cfg.get(f"sensors.potentiometer.{n}", int if n == "adc_bits" else float)
    imu = lambda n: cfg.get(f"sensors.imu.{n}")
    travel = cfg.get("sensors.potentiometer_travel_m")
    for k, axis in enumerate(cfg.axes):
        o = lambda name: out[k, O[name]]
        pre = axis + "."
        ch = lambda s: chans.get((axis, s))
        cpr = plant.axis_param(axis, "counts_per_rad")
        # commands
        cols[pre + "beta_ref"] = _hold_ticks(prof.values[axis], rpt) if prof.kind == "position" else np.zeros(t_rows.size)
        cols[pre + "counts_ref"] = _hold_ticks(cmd[:, k], rpt).astype(np.int64) if prof.kind == "position" else np.zeros(t_rows.size, np.int64)
        cols[pre + "theta_ref"] = cols[pre + "counts_ref"] / cpr
        cols[pre + "omega_cmd"] = o("omega_cmd")
        # clean readings
        rd = sensors.current_readings(
            o("i"), o("i_cmd"), bias=cfg.bench(axis, "current_bias_a"), noise=cur("noise_a"),
            demand_noise=cur("demand_noise_a"), second_gain=cur("second_sensor_gain"),
            second_noise=cur("second_sensor_noise_a"), bits=cur("adc_bits"), full_scale=cur("adc_range_a"),
            rng_1=rng_for(f"sensor.current1.{axis}"), rng_2=rng_for(f"sensor.current2.{axis}"),
            rng_d=rng_for(f"sensor.demand.{axis}"))
        counts_clean = sensors.encoder_counts(o("theta"), cpr, cfg.get("sensors.encoder.phase_counts"))
        y_a_clean = sensors.potentiometer(
            o("stroke"), travel=travel, bias=cfg.bench(axis, "potentiometer_bias_m"),
            gain_error=cfg.bench(axis, "potentiometer_gain_error"), nonlinearity=pot("nonlinearity_m"),
            noise=pot("noise_m"), bits=pot("adc_bits"), rng=rng_for(f"sensor.pot.{axis}"))
        beta_clean = sensors.imu(
            beta_true, tm.log_period, axis=k, lag_s=imu("lag_s"), cross_axis=imu("cross_axis"),
            offset=math.radians(cfg.bench(axis, "imu_offset_deg")), noise=math.radians(imu("noise_deg")),
            rate_hz=imu("rate_hz"), latency_s=imu("latency_s"), rng=rng_for(f"sensor.imu.{axis}"))
        # faults on the readings (power unit: on the demand reading in virtual mode)
        i_ref_raw = faults_mod.apply(rd["i_ref_raw"], ch("i_ref"))
        if mode == "virtual":
            i_ref_raw = faults_mod.apply(i_ref_raw, ch("power_unit"))
        th_ch = ch("theta")
        if th_ch is not None:
            th_ch = faults_mod.Channel(th_ch.offset * cpr, th_ch.scale, th_ch.hold)
        counts = np.floor(faults_mod.apply(counts_clean.astype(float), th_ch) + 0.5).astype(np.int64)
        raw = {
            "i_ref_raw": i_ref_raw,
            "i_meas_1_raw": faults_mod.apply(rd["i_meas_1_raw"], ch("i_meas_1")),
            "i_meas_2_raw": faults_mod.apply(rd["i_meas_2_raw"], ch("i_meas_2")),
            "y_a_raw": faults_mod.apply(y_a_clean, ch("y_a")),
            "beta_raw": faults_mod.apply(beta_clean, ch("beta")),
        }
        theta = counts / cpr
        ticks = {n: v[::rpt] for n, v in raw.items()}
        ticks["theta"] = theta[::rpt]
        fw = teensy_chain.process(cfg, ticks)
        theta_dot_f_clean = _hold_ticks(fw["theta_dot_f"], rpt)
        theta_dot_f = faults_mod.apply(theta_dot_f_clean, ch("theta_dot_f"))
        cols.update({pre + n: v for n, v in raw.items()})
        cols[pre + "counts"] = counts
        cols[pre + "counts_loop"] = np.rint(o("counts_loop")).astype(np.int64)
        cols[pre + "theta"] = theta
        cols[pre + "theta_dot_raw"] = _hold_ticks(fw["theta_dot_raw"], rpt)
        cols[pre + "theta_dot_f"] = theta_dot_f
        cols[pre + "beta"] = raw["beta_raw"]
        for n in ("i_ref", "i_meas_1", "i_meas_2", "y_a"):
            cols[pre + n] = _hold_ticks(fw[n], rpt)
        cols[pre + "limit_pos"] = o("limit_pos") > 0.5
        cols[pre + "limit_neg"] = o("limit_neg") > 0.5
        cols[pre + "tripped"] = o("tripped") > 0.5
        # plant truth
        for src, dst in (("theta", "theta_true"), ("theta_dot", "theta_dot_true"), ("beta", "beta_true"),
                         ("beta_dot", "beta_dot_true"), ("i", "i_true"), ("i_cmd", "i_cmd"),
                         ("i_target", "i_target"), ("voltage", "voltage"), ("force", "force"),
                         ("stroke", "stroke_true"), ("friction", "friction")):
            cols[pre + dst] = o(src)
        cols[pre + "d_motor"] = dist[:, k, 0].copy()
        cols[pre + "d_nozzle"] = dist[:, k, 1].copy()
        # ground truth of the injected faults: deviation of each reading
        truth = {
            "power_unit": (o("i_target") - o("i_cmd")) if mode == "physical" else (i_ref_raw - faults_mod.apply(rd["i_ref_raw"], ch("i_ref"))),
            "i_ref": faults_mod.apply(rd["i_ref_raw"], ch("i_ref")) - rd["i_ref_raw"],
            "i_meas_1": raw["i_meas_1_raw"] - rd["i_meas_1_raw"],
            "i_meas_2": raw["i_meas_2_raw"] - rd["i_meas_2_raw"],
            "theta": (counts - counts_clean) / cpr,
            "theta_dot_f": theta_dot_f - theta_dot_f_clean,
            "beta": raw["beta_raw"] - beta_clean,
            "y_a": raw["y_a_raw"] - y_a_clean,
        }
        for s in faults_mod.SIGNALS:
            if ch(s) is not None:
                cols[f"{pre}fault.{s}"] = truth[s]
    return cols
