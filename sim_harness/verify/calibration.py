"""Threshold calibration from fault-free simulated residuals.

For residual ``i`` with persistence ``N_i`` the statistic is the sustained
peak ``P_i = max_n min_{n-N_i < m <= n} |r_i[m]|``: the largest level the
residual stays above for ``N_i`` consecutive samples, over every
fault-free run given (after the ``inhibit_samples`` warm-up). The
recommended threshold is ``margin * P_i`` rounded up to two significant
digits. ``python3 -m sim_harness.verify.calibration`` prints the table for the
default configuration (the provenance of ``[fdi.residuals]``).
"""
from __future__ import annotations

import math

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from codegen.apps.fly_safe import fly_safe_design
from codegen.config import load_config
from sim_harness.sim.simulator import simulate
from sim_harness.verify.reference import firmware_inputs, run_float64

EXPERIMENTS = ("step", "sine", "mission")


def sustained_peak(r, n):
    """``max_k min(|r[k-n+1..k]|)`` (residual units); 0 for runs shorter than ``n``."""
    a = np.abs(np.asarray(r, float))
    if a.size < n:
        return 0.0
    return float(sliding_window_view(a, n).min(axis=1).max())


def round_up(x, digits=2):
    """``x`` rounded up to ``digits`` significant digits."""
    if x <= 0:
        return x
    e = math.floor(math.log10(x)) - digits + 1
    return math.ceil(x / 10**e - 1e-9) * 10**e


def fault_free_peaks(design, experiments=EXPERIMENTS, seeds=(0, 1, 2), config=None):
    """``{(axis, residual): sustained peak}`` over fault-free runs (float64 reference)."""
    peaks = {}
    skip = design.settings.inhibit_samples
    for exp in experiments:
        for seed in seeds:
            log = simulate(config, experiment=exp, seed=seed, progress=False)
            res = run_float64(design, firmware_inputs(design, log)).residuals[skip:]
            col = 0
            for ax in design.axes:
                for b in ax.banks:
                    for sec, lim in zip(b.sections, b.limits):
                        key = (ax.name, sec.name)
                        peaks[key] = max(peaks.get(key, 0.0), sustained_peak(res[:, col], lim.persistence))
                        col += 1
    return peaks


def recommend_thresholds(peaks, margin=1.5):
    """``{residual: threshold}``: ``margin`` x the largest peak over the axes, rounded up."""
    out = {}
    for (_, name), p in peaks.items():
        out[name] = max(out.get(name, 0.0), p)
    return {name: round_up(margin * p) for name, p in out.items()}


def main():
    design = fly_safe_design(load_config())
    peaks = fault_free_peaks(design)
    rec = recommend_thresholds(peaks)
    print("residual   axis    sustained peak   configured   recommended (1.5 x, 2 digits up)")
    for (axis, name), p in peaks.items():
        print(f"{name:<10} {axis:<7} {p:<16.4g} {design.threshold(axis, name):<12.4g} {rec[name]:.4g}")


if __name__ == "__main__":
    main()
