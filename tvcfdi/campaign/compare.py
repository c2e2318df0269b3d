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
import numbers
from pathlib import Path


class CompareError(ValueError):
    """A summary that cannot be compared: the message names the file and the field."""


def _kind(v, kinds):
    """Is ``v`` one of ``kinds`` (JSON's true/false are no numbers)?"""
    return isinstance(v, kinds) and (bool in kinds or not isinstance(v, bool))


def _check(path, data):
    """The fields :func:`compare` reads, of the kinds it reads them as (else :class:`CompareError`)."""
    def need(obj, key, where, kinds, optional=False, null=False):
        if not isinstance(obj, dict):
            raise CompareError(f"{path}: {where or 'the file'}: expected an object, got {type(obj).__name__}")
        if key not in obj:
            if optional:
                return None
            raise CompareError(f"{path}: {where + '.' if where else ''}{key}: missing")
        v = obj[key]
        if (v is None and null) or _kind(v, kinds):
            return v
        raise CompareError(f"{path}: {where + '.' if where else ''}{key}: expected "
                           f"{' or '.join(k.__name__ for k in kinds)}{' or null' if null else ''}, "
                           f"got {type(v).__name__}")

    num = (numbers.Number,)
    need(data, "campaign", "", (str,))
    need(data, "firmware_digest", "", (str,))
    totals = need(data, "totals", "", (dict,))
    for key in ("worst_critical_ratio", "worst_noise_ratio"):
        w = need(totals, key, "totals", (dict,), optional=True, null=True)
        if w is not None:
            need(w, "ratio", f"totals.{key}", num)
            for k in ("axis", "residual", "case"):
                need(w, k, f"totals.{key}", (str,))
    for key in ("min_detectable", "min_isolated"):
        table = need(data, key, "", (dict,), optional=True)
        for label in table or {}:
            need(table, label, key, num, null=True)
    for name, case in need(data, "cases", "", (dict,)).items():
        where = f"cases.{name}"
        need(data["cases"], name, "cases", (dict,))
        need(case, "false_alarms", where, num, optional=True, null=True)
        need(case, "fault_free_s", where, num, optional=True, null=True)
        for label, f in (need(case, "faults", where, (dict,), optional=True) or {}).items():
            fw = f"{where}.faults.{label}"
            need(case["faults"], label, f"{where}.faults", (dict,))
            for k in ("trials", "detected", "isolated", "wrong_isolations"):
                need(f, k, fw, (int,))
            need(f, "coverage", fw, num)
            d = need(f, "detect_delay_ms", fw, (dict,), optional=True)
            if d is not None:
                need(d, "median", f"{fw}.detect_delay_ms", num, optional=True, null=True)
    return data


def load_summary(path):
    """A summary.json, or the one in a campaign directory, checked (:class:`CompareError`)."""
    p = Path(path)
    f = p / "summary.json" if p.is_dir() else p
    try:
        data = json.loads(f.read_text())
    except OSError as exc:
        raise CompareError(f"{f}: cannot read ({exc.strerror or exc})") from None
    except (UnicodeDecodeError, ValueError) as exc:
        raise CompareError(f"{f}: not JSON ({exc})") from None
    return _check(f, data)


def differences(before, after):
    """What makes two summaries not of one run of one campaign: ``[text]``
    (the campaign name first, then seeds and detect window)."""
    out = []
    if before["campaign"] != after["campaign"]:
        out.append(f"campaign {before['campaign']!r} against {after['campaign']!r}")
    for key, what in (("seeds", "seeds"), ("detect_window_s", "detect window")):
        if before.get(key) != after.get(key):
            out.append(f"{what} differ")
    return out


def _pair(a, b, fmt="{}"):
    show = lambda v: "-" if v is None else fmt.format(v)
    sa, sb = show(a), show(b)
    return sa if sa == sb else f"{sa} -> {sb}"


def compare(before, after):
    """Markdown comparing two summary dicts of one campaign."""
    name = (after["campaign"] if before["campaign"] == after["campaign"]
            else f"{before['campaign']}` -> `{after['campaign']}")
    lines = [f"campaign `{name}`: firmware {before['firmware_digest'][:12]} -> "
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
