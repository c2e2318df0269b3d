"""Two campaign summaries side by side, as Markdown (``tvcfdi compare BEFORE AFTER``).

One table per campaign: per case the false alarms and fault-free time,
per fault label detected / isolated / wrong isolations out of the trials,
median detection delay and coverage, each as ``before -> after``; then
the smallest detectable faults and the margins (largest fault-free critical
and noise ratios, when both summaries have them). Cases or labels present in only one
summary show ``-`` on the other side.
"""
from __future__ import annotations

import json
from pathlib import Path


def load_summary(path):
    """A summary.json, or the one in a campaign directory."""
    p = Path(path)
    return json.loads((p / "summary.json" if p.is_dir() else p).read_text())


def _pair(a, b, fmt="{}"):
    show = lambda v: "-" if v is None else fmt.format(v)
    sa, sb = show(a), show(b)
    return sa if sa == sb else f"{sa} -> {sb}"


def compare(before, after):
    """Markdown comparing two summary dicts of one campaign."""
    lines = [f"campaign `{after['campaign']}`: firmware {before['firmware_digest'][:12]} -> "
             f"{after['firmware_digest'][:12]}", "",
             "| case | fault | false alarms (fault-free s) | detected | isolated | wrong | median delay ms | coverage |",
             "|---|---|---|---|---|---|---|---|"]
    cases = list(before["cases"]) + [c for c in after["cases"] if c not in before["cases"]]
    for name in cases:
        ca, cb = before["cases"].get(name, {}), after["cases"].get(name, {})
        fa = _pair(ca.get("false_alarms"), cb.get("false_alarms"))
        ff = _pair(ca.get("fault_free_s"), cb.get("fault_free_s"), "{:.0f}")
        labels = list(ca.get("faults", {})) + [k for k in cb.get("faults", {}) if k not in ca.get("faults", {})]
        if not labels:
            lines.append(f"| {name} | - | {fa} ({ff}) | | | | | |")
        for label in labels:
            x, y = ca.get("faults", {}).get(label, {}), cb.get("faults", {}).get(label, {})
            frac = lambda f, k: None if not f else f"{f[k]}/{f['trials']}"
            med = lambda f: (f.get("detect_delay_ms") or {}).get("median") if f else None
            cov = lambda f: 100 * f["coverage"] if f else None
            lines.append(f"| {name} | {label} | {fa} ({ff}) | {_pair(frac(x, 'detected'), frac(y, 'detected'))} | "
                         f"{_pair(frac(x, 'isolated'), frac(y, 'isolated'))} | "
                         f"{_pair(x.get('wrong_isolations') if x else None, y.get('wrong_isolations') if y else None)} | "
                         f"{_pair(med(x), med(y), '{:.0f}')} | {_pair(cov(x), cov(y), '{:.0f} %')} |")
    for key, what in (("min_detectable", "detected"), ("min_isolated", "isolated")):
        md_a, md_b = before.get(key, {}), after.get(key, {})
        if md_a or md_b:
            lines += ["", f"| smallest {what} in >= 90 % | before -> after |", "|---|---|"]
            for k in list(md_a) + [k for k in md_b if k not in md_a]:
                lines.append(f"| {k} | {_pair(md_a.get(k), md_b.get(k), '{:g}')} |")
    worst = [(what, before["totals"].get(key), after["totals"].get(key))
             for key, what in (("worst_critical_ratio", "critical ratio"), ("worst_noise_ratio", "noise ratio"))]
    worst = [w for w in worst if w[1] or w[2]]
    if worst:
        lines += ["", "| largest fault-free | before -> after |", "|---|---|"]
        show = lambda w: None if not w else f"{w['ratio']:.3f} ({w['axis']} {w['residual']}, {w['case']})"
        lines += [f"| {what} | {_pair(show(a), show(b))} |" for what, a, b in worst]
    return "\n".join(lines)
