"""Every figure of the tool, in the style of the paper's Figs. 9-19
(matplotlib, Agg): ``simulate``, ``verify --plot``, ``replay`` and the
identification report draw through this module.

* :func:`plot_reference`     Fig. 9: commanded and achieved deflection
* :func:`plot_power_stage`   Figs. 10-12, 16-17: current demand and both readings
* :func:`plot_mechanical`    Figs. 13-15, 18-19: theta_dot_f, beta, y_a vs L_g theta
* :func:`plot_bank`          one bank of the FDI: each residual in its unit with
                             its threshold (+-t, the adaptive trace where it
                             moves), samples over it marked, and the bank's
                             verdict band (healthy / inhibited / detected /
                             isolated: fault / not isolable)
* :func:`plot_identification` a fit: measured and model, a zoom, the error
* :func:`write_run_figures`, :func:`write_fdi_figures`: PNG files

The signal figures take an optional ``fdi`` (:class:`tvcfdi.fdi_run.FdiRun`):
the panels of the matching bank are appended. Fault windows ``(axis,
start_s, stop_s, label)`` (a log's injected-fault annotations,
:func:`fault_windows`) are shaded on every panel.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from codegen.discrete.evaluation import DETECTED, HEALTHY, INHIBITED, ISOLATED, NOT_ISOLABLE  # noqa: E402
from sim_harness.sim.log import unit_of  # noqa: E402

FAULT_COLOURS = ("tab:red", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive")
#: verdict band colour per bank state
STATE_COLOURS = {HEALTHY: "#d9f0d3", INHIBITED: "#d0d0d0", DETECTED: "#fee08b", ISOLATED: "#f46d43",
                 NOT_ISOLABLE: "#b2182b"}
STATE_LABELS = {HEALTHY: "healthy", INHIBITED: "inhibited", DETECTED: "detected", ISOLATED: "isolated",
                NOT_ISOLABLE: "not isolable"}
THRESHOLD_COLOUR = "tab:red"


def fault_windows(meta, end_s):
    """``[(axis, start_s, stop_s, label)]`` of the injected faults a log's
    ``meta["faults"]`` annotates (SI, stop clipped to ``end_s``; a fault that
    starts after the end is left out)."""
    out = []
    for f in meta.get("faults", []) or []:
        start = float(f["start_s"])
        if start >= end_s:
            continue
        stop = f.get("stop_s")
        stop = end_s if stop is None or not np.isfinite(float(stop)) else min(float(stop), end_s)
        out.append((f["axis"], start, stop, f"{f['axis']} {f.get('label') or f['type'] + ' ' + f['signal']}"))
    return out


def shade_faults(ax, windows, axis=None, legend=False):
    """Shade each fault window (of ``axis``, or all) on ``ax``."""
    for i, (a, t0, t1, label) in enumerate(windows):
        if axis is None or a == axis:
            ax.axvspan(t0, t1, color=FAULT_COLOURS[i % len(FAULT_COLOURS)], alpha=0.12, lw=0,
                       label=label if legend else None)


def _label(name, unit):
    return f"{name} ({unit})" if unit else name


def residual_panel(ax, fdi, column, name, unit, windows=(), axis=None):
    """One residual ``r`` over its threshold ``t``: ``r`` (black), ``+-t`` (red,
    dashed; the trace where adaptive), the samples with ``|r| > t`` marked by
    a black strip along the top."""
    t, r = fdi.time, np.asarray(fdi.residuals[:, column], float)
    thr = fdi.threshold_matrix()[:, column]
    ax.plot(t, r, lw=0.7, color="k", label=name)
    kind = "adaptive threshold" if fdi.adaptive(column) else "threshold"
    ax.plot(t, thr, lw=0.8, ls="--", color=THRESHOLD_COLOUR, label=f"+-{kind}")
    ax.plot(t, -thr, lw=0.8, ls="--", color=THRESHOLD_COLOUR)
    over = np.abs(r) > thr
    if over.any():
        ax.fill_between(t, 0.94, 1.0, where=over, transform=ax.get_xaxis_transform(), color="k",
                        lw=0, step="post", label="|r| > threshold")
    ax.set_ylabel(_label(name, unit), fontsize=8)
    shade_faults(ax, windows, axis)
    ax.legend(loc="upper left", fontsize=6, ncol=3)
    ax.grid(True, lw=0.3)


def verdict_band(ax, fdi, status_column, bank, windows=(), axis=None):
    """The bank's state over time as coloured spans, each isolated span
    labelled with the fault the bank names; the fault windows as a strip
    along the bottom."""
    t = fdi.time
    state = fdi.state(status_column)
    verdicts = fdi.verdicts(status_column, bank)
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    change = np.flatnonzero(np.diff(state) != 0) + 1 if state.size else np.array([], int)
    starts = np.concatenate([[0], change]) if state.size else change
    stops = np.concatenate([change, [state.size]]) if state.size else change
    seen = set()
    for k0, k1 in zip(starts, stops):
        s = int(state[k0])
        ax.axvspan(t[k0], t[k1 - 1] + dt, ymin=0.0, ymax=1.0, color=STATE_COLOURS.get(s, "w"), lw=0,
                   label=STATE_LABELS.get(s) if s not in seen else None)
        seen.add(s)
        if s == ISOLATED and (t[k1 - 1] - t[k0]) > 0.02 * (t[-1] - t[0] + dt):
            ax.text(0.5 * (t[k0] + t[k1 - 1]), 0.5, verdicts[k0].split(": ", 1)[1], ha="center", va="center",
                    fontsize=6, clip_on=True)
    for i, (a, t0, t1, _) in enumerate(windows):     # fault windows as outlines: the colours are the verdict's
        if axis is None or a == axis:
            ax.axvspan(t0, t1, ymin=0.0, ymax=0.12, color=FAULT_COLOURS[i % len(FAULT_COLOURS)], lw=0)
    ax.set_yticks([])
    ax.set_ylabel(f"{bank.name}\nverdict", fontsize=8)
    ax.legend(loc="upper right", fontsize=6, ncol=5)


def _bank_of(fdi, axis, bank_name):
    for a, b, cols, scol in fdi.banks():
        if a == axis and b.name == bank_name:
            return b, cols, scol
    return None


def bank_panels(axs, fdi, axis, bank_name, windows=()):
    """Fill ``len(bank) + 1`` axes: one :func:`residual_panel` per residual, then the :func:`verdict_band`."""
    b, cols, scol = _bank_of(fdi, axis, bank_name)
    units = b.units or ("",) * len(cols)
    for ax, col, sec, unit in zip(axs, cols, b.sections, units):
        residual_panel(ax, fdi, col, sec.name, unit, windows, axis)
    verdict_band(axs[len(cols)], fdi, scol, b, windows, axis)


def _n_panels(fdi, axis, bank_name):
    found = _bank_of(fdi, axis, bank_name) if fdi is not None else None
    return (len(found[1]) + 1) if found else 0


def _finish(fig, axs, windows, axis, title):
    shade_faults(axs[0], windows, axis, legend=True)
    axs[-1].set_xlabel("time (s)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def _subtitle(meta):
    return (f" - {meta.get('experiment', '')}" if meta.get("experiment") else "") + \
        (f", scenario {meta['scenario']}" if meta.get("scenario") else "")


def plot_bank(fdi, axis, bank_name, windows=(), title=None):
    """A figure of one bank: its residuals over their thresholds and its verdict band."""
    n = _n_panels(fdi, axis, bank_name)
    if not n:
        raise KeyError(f"no bank {axis}.{bank_name} in the design")
    fig, axs = plt.subplots(n, 1, figsize=(9, 1.9 * n + 0.4), sharex=True, squeeze=False,
                            gridspec_kw={"height_ratios": [3] * (n - 1) + [1]})
    axs = list(axs[:, 0])
    bank_panels(axs, fdi, axis, bank_name, windows)
    return _finish(fig, axs, windows, axis, title or f"{axis} {bank_name}: residuals, thresholds, verdict")


def plot_reference(log, axes_names=None):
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
    fig.suptitle(f"Reference TVC deflection{_subtitle(log.meta)}", fontsize=10)
    fig.tight_layout()
    return fig


def _signal_figure(log, axis, n_signal, fdi, bank_name, height):
    n_fdi = _n_panels(fdi, axis, bank_name)
    ratios = [3] * n_signal + [3] * max(n_fdi - 1, 0) + ([1] if n_fdi else [])
    fig, axs = plt.subplots(n_signal + n_fdi, 1, figsize=(8, height * n_signal + 1.9 * n_fdi), sharex=True,
                            squeeze=False, gridspec_kw={"height_ratios": ratios})
    axs = list(axs[:, 0])
    windows = fault_windows(log.meta, float(log.time[-1]) if len(log) else 0.0)
    if n_fdi:
        bank_panels(axs[n_signal:], fdi, axis, bank_name, windows)
    for ax in axs[:n_signal]:
        shade_faults(ax, windows, axis)
        ax.grid(True, lw=0.3)
    return fig, axs, windows


def plot_power_stage(log, axis="pitch", fdi=None):
    """Current demand and both current readings (A); the power-stage bank's panels appended."""
    fig, axs, windows = _signal_figure(log, axis, 1, fdi, "power_stage", 2.4)
    for s, lw in (("i_ref", 1.0), ("i_meas_1", 0.8), ("i_meas_2", 0.8)):
        axs[0].plot(log.time, log[f"{axis}.{s}"], lw=lw, label=s)
    axs[0].set_ylabel("current (A)")
    axs[0].legend(loc="upper right", fontsize=7)
    return _finish(fig, axs, windows, axis, f"Power stage ({axis}){_subtitle(log.meta)}")


def plot_mechanical(log, axis="pitch", fdi=None, L_g=None):
    """theta_dot_f (rad/s), beta (rad) and y_a vs L_g theta (mm); the mechanical bank's panels appended."""
    fig, axs, windows = _signal_figure(log, axis, 3, fdi, "mechanical", 2.0)
    a = axs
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
    return _finish(fig, axs, windows, axis, f"Mechanical assembly ({axis}){_subtitle(log.meta)}")


def _save(figs, out, dpi):
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, fig in figs:
        p = out / f"{name}.png"
        fig.savefig(p, dpi=dpi)
        plt.close(fig)
        paths.append(p)
    return paths


def run_figures(log, fdi=None):
    """``[(name, Figure)]``: reference, power-stage and mechanical figures of
    every axis of a twin's log, with the FDI's bank panels when ``fdi`` is given."""
    figs = [("reference", plot_reference(log))]
    for axis in log.axes:
        figs.append((f"power_stage_{axis}", plot_power_stage(log, axis, fdi)))
        figs.append((f"mechanical_{axis}", plot_mechanical(log, axis, fdi)))
    return figs


def write_run_figures(log, out_dir, fdi=None, dpi=110):
    """:func:`run_figures` as PNG files in ``out_dir``; returns the paths."""
    return _save(run_figures(log, fdi), out_dir, dpi)


def write_fdi_figures(fdi, out_dir, windows=(), title="", dpi=110):
    """One :func:`plot_bank` figure per bank (``<axis>_<bank>.png``); returns the paths."""
    figs = [(f"{axis}_{b.name}", plot_bank(fdi, axis, b.name, windows,
                                           f"{title}{': ' if title else ''}{axis} {b.name}"))
            for axis, b, _, _ in fdi.banks()]
    return _save(figs, out_dir, dpi)


#: seconds of the fit shown in the zoomed panel
ZOOM_S = 0.5


def plot_identification(result, zoom_s=ZOOM_S):
    """An identification fit (:class:`codegen.identify.estimators.Identification`):
    per output, measured vs model over the whole log, the same over ``zoom_s``
    around the largest error, and the error ``measured - model``, in the
    output's unit."""
    outs = list(result.simulated)
    t = np.asarray(result.time, float)
    fig, axs = plt.subplots(len(outs), 3, figsize=(13, 2.5 * len(outs)), squeeze=False,
                            gridspec_kw={"width_ratios": [3, 2, 3]})
    for row, o in zip(axs, outs):
        y, yh = np.asarray(result.measured[o], float), np.asarray(result.simulated[o], float)
        unit = unit_of(f"{result.axis}.{o}")
        err = y - yh
        k = int(np.nanargmax(np.abs(err))) if err.size else 0
        lo, hi = t[k] - zoom_s / 2, t[k] + zoom_s / 2
        for ax in row[:2]:
            ax.plot(t, y, lw=0.8, label="measured")
            ax.plot(t, yh, lw=0.8, ls="--", label="model")
            ax.set_ylabel(_label(o, unit), fontsize=8)
            ax.grid(True, lw=0.3)
        row[0].axvspan(lo, hi, color="0.85", lw=0, label="zoom")
        row[0].legend(loc="upper right", fontsize=7)
        sel = (t >= lo) & (t <= hi)
        row[1].set_xlim(lo, hi)
        if sel.any():
            both = np.concatenate([y[sel], yh[sel]])
            pad = 0.05 * (np.nanmax(both) - np.nanmin(both) or 1.0)
            row[1].set_ylim(np.nanmin(both) - pad, np.nanmax(both) + pad)
        row[1].set_title(f"zoom: {zoom_s:g} s around the largest error", fontsize=8)
        row[2].plot(t, err, lw=0.7, color="tab:red", label="measured - model")
        row[2].set_ylabel(_label(f"error {o}", unit), fontsize=8)
        row[2].legend(loc="upper right", fontsize=7)
        row[2].grid(True, lw=0.3)
    for ax in axs[-1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(f"{result.source}: {result.experiment} (NRMSE "
                 + ", ".join(f"{k} {100 * v:.1f} %" for k, v in result.nrmse.items()) + ")")
    fig.tight_layout()
    return fig


def write_identification_figure(result, path, dpi=90):
    """:func:`plot_identification` as a PNG at ``path``."""
    fig = plot_identification(result)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return Path(path)
