"""Figures in the style of the paper's Figs. 9-19 (matplotlib, Agg).

* :func:`plot_reference`      Fig. 9: reference (and achieved) TVC deflection
* :func:`plot_power_stage`    Figs. 10-12, 16-17: current demand and both
                              current readings, then any residuals
* :func:`plot_mechanical`     Figs. 13-15, 18-19: theta_dot_f, beta, y_a vs
                              L_g theta, then any residuals
* :func:`plot_run`            all of the above into a directory

Residual hook: every figure function takes ``residuals``, a mapping
``name -> array`` sampled either on the log rows or on the 1 kHz firmware
ticks (detected from its length); each becomes one more panel, with the
injected faults' active windows shaded, as in Figs. 16-19.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sim_harness.sim.log import SimLog

FAULT_COLOURS = ("tab:red", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive")


def _fault_windows(log: SimLog, axis: str | None = None):
    end = float(log.time[-1]) if len(log) else 0.0
    for i, f in enumerate(log.meta.get("faults", [])):
        if axis is not None and f["axis"] != axis:
            continue
        stop = f["stop_s"] if f.get("stop_s") is not None else end
        if f["start_s"] >= end:
            continue
        label = f.get("label") or f"{f['type']} {f['signal']}"
        yield f["start_s"], min(stop, end), f"{f['axis']} {label}", FAULT_COLOURS[i % len(FAULT_COLOURS)]


def shade_faults(ax, log: SimLog, axis: str | None = None, legend: bool = False) -> None:
    """Shade each scheduled fault's active window on ``ax``."""
    for t0, t1, label, colour in _fault_windows(log, axis):
        ax.axvspan(t0, t1, color=colour, alpha=0.12, lw=0, label=label if legend else None)


def _time_for(log: SimLog, values: np.ndarray) -> np.ndarray:
    if values.shape[0] == len(log):
        return log.time
    ticks = log.time[log["tick"].astype(bool)]
    if values.shape[0] == ticks.size:
        return ticks
    raise ValueError(f"residual of length {values.shape[0]} matches neither the log ({len(log)}) "
                     f"nor the firmware ticks ({ticks.size})")


def _finish(fig, axes, log: SimLog, axis: str, title: str, residuals: dict | None):
    for name, values in (residuals or {}).items():
        ax = axes[len(axes) - len(residuals) + list(residuals).index(name)]
        values = np.asarray(values)
        ax.plot(_time_for(log, values), values, lw=0.8, color="k")
        ax.set_ylabel(name)
    for i, ax in enumerate(axes):
        shade_faults(ax, log, axis, legend=(i == 0))
        ax.grid(True, lw=0.3)
    if any(True for _ in _fault_windows(log, axis)):
        axes[0].legend(loc="upper left", fontsize=7)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"{title} - {log.meta.get('experiment', '')}"
                 + (f", scenario {log.meta['scenario']}" if log.meta.get("scenario") else ""), fontsize=10)
    fig.tight_layout()
    return fig


def plot_reference(log: SimLog, axes_names=None):
    """Fig. 9: commanded and achieved deflection (deg) per axis."""
    names = tuple(axes_names or log.axes)
    fig, axs = plt.subplots(len(names), 1, figsize=(8, 2.4 * len(names)), sharex=True, squeeze=False)
    for ax, axis in zip(axs[:, 0], names):
        ax.plot(log.time, np.degrees(log[f"{axis}.beta_ref"]), lw=1.0, label="reference (command)")
        ax.plot(log.time, np.degrees(log[f"{axis}.beta_true"]), lw=0.8, ls="--", label="achieved")
        ax.set_ylabel(f"{axis} beta (deg)")
        ax.legend(loc="upper right", fontsize=7)
        ax.grid(True, lw=0.3)
    axs[-1, 0].set_xlabel("time (s)")
    fig.suptitle(f"Reference TVC deflection - {log.meta.get('experiment', '')}", fontsize=10)
    fig.tight_layout()
    return fig


def plot_power_stage(log: SimLog, axis: str = "pitch", residuals: dict | None = None):
    """Current demand and both current readings (A); residual panels appended."""
    n = 1 + len(residuals or {})
    fig, axs = plt.subplots(n, 1, figsize=(8, 2.4 * n), sharex=True, squeeze=False)
    ax = axs[0, 0]
    for s, lw in (("i_ref", 1.0), ("i_meas_1", 0.8), ("i_meas_2", 0.8)):
        ax.plot(log.time, log[f"{axis}.{s}"], lw=lw, label=s)
    ax.set_ylabel("current (A)")
    ax.legend(loc="upper right", fontsize=7)
    return _finish(fig, list(axs[:, 0]), log, axis, f"Power stage ({axis})", residuals)


def plot_mechanical(log: SimLog, axis: str = "pitch", residuals: dict | None = None, L_g: float | None = None):
    """theta_dot_f (rad/s), beta (rad) and y_a vs L_g theta (mm); residual panels appended."""
    n = 3 + len(residuals or {})
    fig, axs = plt.subplots(n, 1, figsize=(8, 2.0 * n), sharex=True, squeeze=False)
    a = axs[:, 0]
    a[0].plot(log.time, log[f"{axis}.theta_dot_f"], lw=0.8, label="theta_dot_f")
    a[0].plot(log.time, log[f"{axis}.theta_dot_true"], lw=0.6, alpha=0.6, label="true")
    a[0].set_ylabel("motor speed (rad/s)")
    a[1].plot(log.time, log[f"{axis}.beta"], lw=0.8, label="beta (IMU)")
    a[1].plot(log.time, log[f"{axis}.beta_true"], lw=0.6, alpha=0.6, label="true")
    a[1].set_ylabel("beta (rad)")
    lg = L_g if L_g is not None else log.meta["L_g"][axis]
    a[2].plot(log.time, 1e3 * log[f"{axis}.y_a"], lw=0.8, label="y_a (pot)")
    a[2].plot(log.time, 1e3 * lg * log[f"{axis}.theta"], lw=0.6, alpha=0.7, label="L_g theta")
    a[2].set_ylabel("stroke (mm)")
    for ax in a[:3]:
        ax.legend(loc="upper right", fontsize=7)
    return _finish(fig, list(a), log, axis, f"Mechanical assembly ({axis})", residuals)


def plot_run(log: SimLog, out_dir, residuals: dict | None = None, dpi: int = 110) -> list:
    """Write reference, power-stage and mechanical figures (PNG) for every
    axis.  ``residuals`` is ``{axis: {"power_stage": {name: array},
    "mechanical": {name: array}}}`` (either part optional).  Returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    figs = [("reference", plot_reference(log))]
    for axis in log.axes:
        res = (residuals or {}).get(axis)
        figs.append((f"power_stage_{axis}", plot_power_stage(log, axis, res.get("power_stage") if res else None)))
        figs.append((f"mechanical_{axis}", plot_mechanical(log, axis, res.get("mechanical") if res else None)))
    for name, fig in figs:
        p = out / f"{name}.png"
        fig.savefig(p, dpi=dpi)
        plt.close(fig)
        paths.append(p)
    return paths
