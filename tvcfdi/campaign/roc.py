"""The trade-off curve: detection against false alarms as every threshold is
scaled by ``lambda`` (:data:`~tvcfdi.campaign.metrics.ROC_SCALES`), from
the stored runs alone (no run is simulated or evaluated again).

Per run the campaign stored, at each ``lambda``, the fault-free stretches in
which each bank alarms and each fault's detection delay
(:mod:`tvcfdi.campaign.metrics`, where the rescaled evaluation and its
approximations are stated). Here, over every ok run of the campaign:

* false alarms at ``lambda``: the stretches summed over runs and banks, per
  hour of fault-free time, with the one-sided 95 % Poisson upper bound
  (:func:`~tvcfdi.campaign.summary.far_upper_per_h`); at ``lambda = 1`` next
  to the firmware's own episode count;
* per fault group (:mod:`tvcfdi.campaign.groups`) and magnitude: trials,
  detected within the window, and the median delay of the detected ones.

"What do I lose if I raise the thresholds 20 %?": the ``lambda = 1.2`` column
against ``lambda = 1``.
"""
from __future__ import annotations

import numpy as np

from tvcfdi.campaign.groups import fault_groups
from tvcfdi.campaign.metrics import ROC_SCALES


def roc(campaign, rows, far_upper_per_h):
    """``summary.json["roc"]`` (see the module docstring)."""
    scales = list(ROC_SCALES)
    ok = [r for r in rows if r["ok"]]
    T = sum(r["fault_free_s"] for r in ok)
    stretches = np.zeros(len(scales), np.int64)
    for r in ok:
        for b in r.get("roc_false_alarms") or ():
            stretches += np.asarray(b["episodes"], np.int64)
    out = {"scales": scales, "fault_free_s": T, "false_alarm_stretches": stretches.tolist(),
           "far_per_h": [float(k) / T * 3600.0 if T > 0 else None for k in stretches],
           "far_upper_95_per_h": [far_upper_per_h(int(k), T) for k in stretches],
           "false_alarms_at_1": sum(len(r["false_alarms"]) for r in ok), "faults": {}}
    for key, g in fault_groups(campaign, rows).items():
        if not g.banks:
            continue
        detected, delay = [], []
        for m in g.magnitudes:
            delays = np.array([[np.nan if d is None else d for d in (f.get("roc_detect_ms") or [None] * len(scales))]
                               for f in g.trials[m]], float).reshape(-1, len(scales))
            hit = ~np.isnan(delays)
            detected.append(hit.sum(axis=0).tolist())
            delay.append([float(np.median(delays[hit[:, j], j])) if hit[:, j].any() else None
                          for j in range(len(scales))])
        out["faults"][key] = {"label": g.label, "case": g.base, "unit": g.unit, "magnitudes": g.magnitudes,
                              "trials": [len(g.trials[m]) for m in g.magnitudes], "detected": detected,
                              "detect_delay_ms_median": delay}
    return out
