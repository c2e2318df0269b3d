"""The detectability map: where in the operating envelope a fault is seen,
and from which size on.

Per stored fault trial (:func:`region_counts`, called by
:func:`tvcfdi.campaign.metrics.evaluate_run`): over the fault's active
samples from ``detect_window_s`` after its onset (the reaction the detection
figures already allow), binned by the faulted axis's operating point
(true ``|beta|`` in deg, ``|d beta/dt|`` in deg/s, motor current ``|i|`` in A;
bins ``[e_j, e_{j+1})``, the last one open above), the seconds spent in each
bin, those in which the fault's bank alarms (detected, isolated or not
isolable: out of "healthy") and those in which it isolates this fault.

Per fault group (:mod:`tvcfdi.campaign.groups`) and bin, pooled over the
trials of each magnitude: the detected share ``alarm_s / s`` and the
isolated share ``isolated_s / s`` (None with less than :data:`MIN_SECONDS`
in the bin), and the smallest magnitude from which on every larger one with
data in the bin reaches :data:`~tvcfdi.campaign.summary.DETECTION_RATE`
(None: not even the largest; the map's "blind" cells). Two maps: ``beta_rate``
(``|beta|`` x ``|d beta/dt|``, current summed over) for every fault, and
``beta_current`` (``|beta|`` x ``|i|``) for faults of a current signal.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_harness.sim.faults import SIGNALS
from tvcfdi.campaign.groups import fault_groups

#: seconds a bin needs (pooled over a magnitude's trials) to give a share
MIN_SECONDS = 0.2
#: the map's axes: (key in summary.json, Edges field, label)
AXES = (("abs_beta_deg", "beta_deg", "|beta| (deg)"), ("abs_beta_rate_deg_s", "rate_deg_s", "|d beta/dt| (deg/s)"),
        ("abs_current_a", "current_a", "|i| (A)"))


@dataclass(frozen=True)
class Edges:
    """Lower bin edges of the operating point (``[detectability]`` of a campaign file)."""

    beta_deg: tuple = (0.0, 1.0, 2.0, 4.0, 6.0, 8.0)
    rate_deg_s: tuple = (0.0, 1.0, 5.0, 15.0, 50.0)
    current_a: tuple = (0.0, 0.5, 1.0, 2.0, 3.0, 5.0)

    def shape(self):
        return len(self.beta_deg), len(self.rate_deg_s), len(self.current_a)

    def plain(self):
        return {"beta_deg": list(self.beta_deg), "rate_deg_s": list(self.rate_deg_s),
                "current_a": list(self.current_a)}


def operating_point(log, axes):
    """``{axis: (n, 3)}`` of a simulator log at the firmware's samples: true
    ``|beta|`` (deg), ``|d beta/dt|`` (deg/s), ``|i|`` (A)."""
    sel = np.asarray(log.columns["tick"], bool)
    return {a: np.column_stack([np.degrees(np.abs(log.columns[f"{a}.beta_true"][sel])),
                                np.degrees(np.abs(log.columns[f"{a}.beta_dot_true"][sel])),
                                np.abs(log.columns[f"{a}.i_true"][sel])]) for a in axes}


def _bins(edges, op):
    """Flat bin index of each row of ``op`` (k, 3)."""
    idx = [np.clip(np.searchsorted(np.asarray(e, float), op[:, j], side="right") - 1, 0, len(e) - 1)
           for j, e in enumerate((edges.beta_deg, edges.rate_deg_s, edges.current_a))]
    nb, nr, nc = edges.shape()
    return (idx[0] * nr + idx[1]) * nc + idx[2]


def region_counts(edges, op, alarm, isolated, dt=1e-3):
    """The stored map counts of one trial: ``[{"beta_bin", "rate_bin",
    "current_bin", "seconds", "alarm_s", "isolated_s"}]`` of its non-empty bins
    (``op`` (k, 3) the operating point at its k samples, ``alarm`` / ``isolated``
    (k,) its bank's state there, ``dt`` the sample time)."""
    if op.shape[0] == 0:
        return []
    size = int(np.prod(edges.shape()))
    b = _bins(edges, op)
    counts = [np.bincount(b, weights=w, minlength=size) for w in
              (np.ones(b.size), np.asarray(alarm, float), np.asarray(isolated, float))]
    nb, nr, nc = edges.shape()
    out = []
    for k in np.flatnonzero(counts[0]):
        out.append({"beta_bin": int(k // (nr * nc)), "rate_bin": int(k // nc % nr), "current_bin": int(k % nc),
                    "seconds": float(counts[0][k] * dt), "alarm_s": float(counts[1][k] * dt),
                    "isolated_s": float(counts[2][k] * dt)})
    return out


def _smallest(magnitudes, shares, rate):
    """The smallest magnitude from which on every larger one with a share reaches ``rate`` (None if none)."""
    best = None
    for m, share in sorted(zip(magnitudes, shares), key=lambda p: p[0], reverse=True):
        if share is None:
            continue
        if share < rate:
            break
        best = m
    return best


def _map(trials, magnitudes, edges, x, y, rate):
    """One 2-D map (``x``, ``y``: indices into :data:`AXES`), pooled per magnitude."""
    shape = edges.shape()
    sums = np.zeros((len(magnitudes), shape[x], shape[y], 3))
    keys = ("beta_bin", "rate_bin", "current_bin")
    for i, m in enumerate(magnitudes):
        for f in trials[m]:
            for reg in f.get("regions") or ():
                sums[i, reg[keys[x]], reg[keys[y]]] += (reg["seconds"], reg["alarm_s"], reg["isolated_s"])
    seconds = sums[..., 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        share = sums[..., 1:] / seconds[..., None]
    enough = seconds >= MIN_SECONDS
    out = {"x": AXES[x][0], "x_edges": list(getattr(edges, AXES[x][1])),
           "y": AXES[y][0], "y_edges": list(getattr(edges, AXES[y][1])),
           "seconds": seconds.round(6).tolist()}
    for j, what in enumerate(("detected", "isolated")):
        cells = np.where(enough, share[..., j], np.nan)
        out[what] = [[[None if np.isnan(v) else round(float(v), 6) for v in row] for row in mat] for mat in cells]
        out[f"smallest_{what}"] = [[_smallest(magnitudes, [out[what][i][a][b] for i in range(len(magnitudes))], rate)
                                    for b in range(shape[y])] for a in range(shape[x])]
    return out


def detectability(campaign, rows, rate):
    """``summary.json["detectability"]``: per fault group with a bank and a
    magnitude (see the module docstring)."""
    edges = campaign.edges
    out = {}
    for key, g in fault_groups(campaign, rows).items():
        magnitudes = [m for m in g.magnitudes if m is not None]
        if not g.banks or not magnitudes:
            continue
        maps = {"beta_rate": _map(g.trials, magnitudes, edges, 0, 1, rate)}
        if SIGNALS[g.signal][0] == "current":
            maps["beta_current"] = _map(g.trials, magnitudes, edges, 0, 2, rate)
        out[key] = {"label": g.label, "case": g.base, "axes": sorted(g.axes), "banks": sorted(g.banks),
                    "unit": g.unit, "magnitudes": magnitudes, "trials": [len(g.trials[m]) for m in magnitudes],
                    "min_seconds": MIN_SECONDS, "rate": rate, "maps": maps}
    return out
