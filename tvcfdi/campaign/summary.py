"""``summary.json`` from a campaign's stored rows (no wall-clock figures:
two runs of one campaign give equal summaries).

Per case: runs, failed, fault-free time (axis-seconds, after warm-up),
false-alarm episodes and their rate per hour with its one-sided 95 % upper
bound (Poisson: ``chi2.ppf(0.95, 2 (n + 1)) / 2 / T``, which is ``~3 / T`` for
no event), inhibited time (bank-seconds), and per fault label: trials,
detected, isolated, wrong isolations, median and max delays, mean coverage;
and the margins: per residual the largest fault-free critical ratio (critical
level / threshold: a false alarm at 1) and noise ratio (noise rms / the noise
test's level), over runs and axes, with the worst of each over all cases in
``totals`` (``{"ratio", "case", "axis", "residual"}``).
``min_detectable``: for each swept fault, the smallest magnitude from which
on every swept magnitude is detected in >= 90 % of trials (``min_isolated``:
correctly isolated). ``detectability``: the same per operating region
(:mod:`tvcfdi.campaign.detectability`); ``roc``: detection against false
alarms as the thresholds are scaled (:mod:`tvcfdi.campaign.roc`). Both
come from the stored rows alone.
"""
from __future__ import annotations


import numpy as np
from scipy.stats import chi2

from tvcfdi.campaign.detectability import detectability
from tvcfdi.campaign.roc import roc

DETECTION_RATE = 0.9


def far_upper_per_h(events, seconds, confidence=0.95):
    """One-sided upper confidence bound of a Poisson rate, per hour."""
    if seconds <= 0:
        return None
    return float(chi2.ppf(confidence, 2 * (events + 1)) / 2 / seconds * 3600.0)


def _stats(values):
    vals = [v for v in values if v is not None]
    if not vals:
        return {"median": None, "max": None}
    return {"median": float(np.median(vals)), "max": float(max(vals))}


def case_summary(rows):
    """The per-case block of summary.json from that case's rows."""
    ok = [r for r in rows if r["ok"]]
    ff = sum(r["fault_free_s"] for r in ok)
    fa = sum(len(r["false_alarms"]) for r in ok)
    faults = {}
    for r in ok:
        for f in r["faults"]:
            faults.setdefault(f["label"], []).append(f)
    out = {"runs": len(rows), "failed": len(rows) - len(ok), "fault_free_s": ff, "false_alarms": fa,
           "far_per_h": fa / ff * 3600.0 if ff > 0 else None, "far_upper_95_per_h": far_upper_per_h(fa, ff),
           "inhibited_s": sum(r["inhibited_s"] for r in ok), "faults": {}}
    for label, trials in sorted(faults.items()):
        out["faults"][label] = {
            "trials": len(trials),
            "detected": sum(t["detect_ms"] is not None for t in trials),
            "isolated": sum(t["isolate_ms"] is not None for t in trials),
            "wrong_isolations": sum(bool(t["wrong_isolation"]) for t in trials),
            "detect_delay_ms": _stats(t["detect_ms"] for t in trials),
            "isolate_delay_ms": _stats(t["isolate_ms"] for t in trials),
            "coverage": float(np.mean([t["coverage"] for t in trials])),
            "peak_ratio": _stats(t["peak_ratio"] for t in trials),
        }
    out["margins"] = _margins(ok)
    return out


def _margins(rows):
    """``{"critical_ratio": {residual: max}, "noise_ratio": {residual: max}}`` of rows' fault-free peaks."""
    out = {"critical_ratio": {}, "noise_ratio": {}}
    for r in rows:
        for p in r["peaks"]:
            for key in out:
                v = p.get(key)
                if v is not None:
                    out[key][p["residual"]] = max(out[key].get(p["residual"], 0.0), float(v))
    return out


def _worst(rows_by_case, key):
    """The largest ``key`` peak of any case, run and axis: ``{ratio, case, axis, residual}`` (None if none)."""
    best = None
    for case, rows in rows_by_case.items():
        for r in rows:
            if not r["ok"]:
                continue
            for p in r["peaks"]:
                v = p.get(key)
                if v is not None and (best is None or v > best["ratio"]):
                    best = {"ratio": float(v), "case": case, "axis": p["axis"], "residual": p["residual"]}
    return best


def min_detectable(campaign, cases, count="detected"):
    """``{label: magnitude}`` over the swept cases (see the module docstring);
    ``count="isolated"`` for the smallest correctly isolated in >= 90 %."""
    sweeps = {}
    for c in campaign.cases:
        if c.swept:
            label, value, unit = c.swept
            sweeps.setdefault((c.base, label), []).append((value, c.name))
    labels = [lab for _, lab in sweeps]
    out = {}
    for (base, label), points in sorted(sweeps.items()):
        key = label if labels.count(label) == 1 else f"{base}/{label}"
        smallest = None
        for value, name in sorted(points, reverse=True):
            f = cases[name]["faults"].get(label)
            if not f or f["trials"] == 0 or f[count] < DETECTION_RATE * f["trials"]:
                break
            smallest = value
        out[key] = smallest
    return out


def summarize(campaign, rows, firmware_digest):
    """The summary.json dict of ``rows`` (stored runs of ``campaign``)."""
    by_case = {c.name: [] for c in campaign.cases}
    rows = [r for r in rows if r["case"] in by_case]
    for r in rows:
        by_case[r["case"]].append(r)
    cases = {name: case_summary(sorted(rs, key=lambda r: r["seed"])) for name, rs in by_case.items()}
    total_ff = sum(c["fault_free_s"] for c in cases.values())
    total_fa = sum(c["false_alarms"] for c in cases.values())
    return {"campaign": campaign.name, "firmware_digest": firmware_digest, "arith": campaign.arith,
            "seeds": list(campaign.seeds), "detect_window_s": campaign.detect_window_s,
            "min_detectable": min_detectable(campaign, cases),
            "min_isolated": min_detectable(campaign, cases, "isolated"),
            "detectability": detectability(campaign, rows, DETECTION_RATE),
            "roc": roc(campaign, rows, far_upper_per_h),
            "totals": {"runs": sum(c["runs"] for c in cases.values()),
                       "failed": sum(c["failed"] for c in cases.values()),
                       "fault_free_s": total_ff, "false_alarms": total_fa,
                       "far_per_h": total_fa / total_ff * 3600.0 if total_ff > 0 else None,
                       "far_upper_95_per_h": far_upper_per_h(total_fa, total_ff),
                       "worst_critical_ratio": _worst(by_case, "critical_ratio"),
                       "worst_noise_ratio": _worst(by_case, "noise_ratio")},
            "cases": cases}
