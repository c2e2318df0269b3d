"""Thresholds and persistence from a campaign's fault-free time, by the firmware's own rule.

For residual ``i`` and candidate persistence ``N`` the campaign stores, per
run and axis, the *critical level* ``L`` (:func:`tvcfdi.campaign.metrics.critical_level`):
the smallest threshold at which the firmware's up/down counter never fires
on that run's fault-free samples. Over every run, axis and case of the
training campaign (the profiles, moving axes and bench spread it states)::

    t_i(N) = round_up(margin * max L_i(N), 2 significant digits)
    N_i    = the shortest candidate with t_i(N) <= (1 + tolerance) * min_N t_i(N)

A residual that never fires at any level keeps ``margin`` x its largest
fault-free ``|r|``. A residual with a noise test gets the rms change
``w_i = round_up(noise_margin_i * max noise_rms_i)`` (``[thresholds]
noise_margin``: a number or a table of residual -> margin with ``"*"`` the
default; ``margin`` when absent), ``noise_rms_i`` the largest fault-free
``sqrt(v)`` of its statistic (:func:`tvcfdi.campaign.metrics.rms_change`). An adaptive threshold (floor ``t_i``, gain ``g_i``) is
scaled as a whole: its stored level is ``lambda t_i``
(:mod:`tvcfdi.campaign.metrics`), so the new floor ``t_i(N)`` above comes
with the gains ``g_i t_i(N) / t_i`` (3 significant digits, rounded up; the
rate gain alike, and a shared term's scale by the ratio of the two
residuals' factors). The configuration written is the input one with
``[fdi.residuals.*]`` replaced and a provenance line naming the campaign,
its seeds and the margin; a campaign evaluated with seeds it was trained on
is refused (:func:`training_seeds`).

How much fault-free time is enough (:func:`short_training`): cut the
training time ``T`` (axis-seconds) into ``n = T / tau`` stretches long
enough to be independent (``tau`` at least the persistence ``N dt`` and
the residuals' correlation time). The trained level is the largest of the
``n`` stretches' critical levels; a new stretch of like operation passes it
with probability ``1 / (n + 1)`` (the rank of ``n + 1`` exchangeable
values), whatever their distribution. Per axis-hour that is ``3600 / tau``
stretches, so about ``3600 / (T + tau) ~ 3600 / T`` exceedances of the
unmargined level per axis-hour: ``tau`` and the persistence cancel. With
``T`` under :data:`MIN_TRAINING_S` (one axis-hour) that is more than one an
hour, and only the margin keeps the false alarms down: the tool warns, and
says the figure. (The committed training campaign has about 6.8 axis-hours;
one seed of 2 s about 3 axis-s, some 1,200 exceedances an hour.)
"""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

from codegen.config.files import write_atomic
from sim_harness.sim.config import DEFAULT_CONFIG

PROVENANCE = "# tvcfdi-thresholds:"


class ThresholdError(ValueError):
    """The campaign cannot give thresholds (no fault-free time, residual missing)."""


def round_up(x, digits=2):
    """``x`` rounded up to ``digits`` significant digits (x > 0)."""
    if x <= 0:
        return x
    e = math.floor(math.log10(x)) - digits + 1
    return math.ceil(x / 10**e - 1e-9) * 10**e


def design_thresholds(rows, rule, thresholds, gains=None, noise=None, shares=None):
    """``{residual: (threshold, persistence, detail)}`` from stored campaign rows.

    ``thresholds``: the configuration's current threshold per residual (to
    turn the stored ratios back into residual units); ``gains``: the current
    adaptive gains ``(gain, rate_gain)`` of the residuals that have their own
    term (``detail["gain"]``, ``detail["rate_gain"]``: the new ones, each
    scaled by ``lambda = t_new / t``); ``shares``: ``{residual: (shared
    residual, scale)}`` of the shared terms (``detail["scale"]``: ``scale
    lambda_i / lambda_j``, so that ``k u_j`` scales by ``lambda_i``);
    ``noise``: the residuals with a noise test (``detail["noise_level"]``:
    ``round_up(margin * max noise_rms)``, its new rms change ``w``)."""
    ok = [r for r in rows if r["ok"]]
    if not ok or sum(r["fault_free_s"] for r in ok) <= 0:
        raise ThresholdError("the campaign has no fault-free time to design thresholds from")
    levels, peaks, rms = {}, {}, {}
    for r in ok:
        for lv in r["levels"]:
            key = (lv["residual"], lv["persistence"])
            levels[key] = max(levels.get(key, 0.0), lv["level"])
        for p in r["peaks"]:
            name = p["residual"]
            peaks[name] = max(peaks.get(name, 0.0), p["peak_ratio"] * thresholds[name])
            rms[name] = max(rms.get(name, 0.0), p.get("noise_rms", 0.0))
    out = {}
    for name in thresholds:
        cands = sorted(n for (res, n) in levels if res == name)
        if not cands:
            raise ThresholdError(f"no critical levels stored for {name}")
        t = {n: round_up(rule.margin * levels[(name, n)]) for n in cands}
        if all(levels[(name, n)] == 0 for n in cands):
            t = {n: round_up(rule.margin * peaks.get(name, 0.0)) for n in cands}
        best = min(t.values())
        if best <= 0:
            raise ThresholdError(f"{name}: the residual is identically zero in fault-free time")
        N = next(n for n in cands if t[n] <= (1 + rule.tolerance) * best)
        out[name] = (t[N], N, {"level": levels[(name, N)], "candidates": {n: t[n] for n in cands}})
        if (gains or {}).get(name) is not None:
            gain, rate_gain = gains[name]
            out[name][2]["gain"] = round_up(gain * t[N] / thresholds[name], 3)
            if rate_gain:
                out[name][2]["rate_gain"] = round_up(rate_gain * t[N] / thresholds[name], 3)
        if name in (noise or ()):
            if rms.get(name, 0.0) <= 0:
                raise ThresholdError(f"{name}: no fault-free noise statistic stored (runs of an older campaign?)")
            out[name][2]["noise_level"] = round_up(rule.noise_margin_of(name) * rms[name])
            out[name][2]["noise_rms"] = rms[name]
    for name, (other, scale) in (shares or {}).items():
        lam = {n: out[n][0] / thresholds[n] for n in (name, other)}
        out[name][2]["scale"] = round_up(scale * lam[name] / lam[other], 3)
    return out


#: fault-free training time (axis-s) under which the trained levels are exceeded
#: more than once per axis-hour of like operation (see the module docstring)
MIN_TRAINING_S = 3600.0


def short_training(rows, margin):
    """The warning for too little fault-free training time in ``rows``, or None."""
    T = sum(r["fault_free_s"] for r in rows if r["ok"])
    if T >= MIN_TRAINING_S:
        return None
    return (f"{T:.4g} axis-s of fault-free training time: a threshold at the largest critical level seen in "
            f"T is passed about 3600 / T = {3600.0 / T:.3g} times per axis-hour of like operation (the largest "
            f"of n independent stretches is passed by the next with probability 1/(n+1)); under "
            f"{MIN_TRAINING_S:.0f} axis-s only the margin ({margin:g}) keeps the false alarms down: train on more "
            "seeds or longer runs")


def write_config(config_path, out_path, designed, campaign, margin):
    """Copy the configuration text to ``out_path`` with the designed ``[fdi.residuals.*]``."""
    text = Path(config_path).read_text()
    for name, (thr, pers, detail) in designed.items():
        head = re.search(rf"^\[fdi\.residuals\.{re.escape(name)}\][^\n]*\n", text, re.M)
        if head is None:
            raise ThresholdError(f"{config_path}: no [fdi.residuals.{name}] table to update")
        start = head.end()
        nxt = re.search(r"^\[", text[start:], re.M)
        end = start + nxt.start() if nxt else len(text)
        body = text[start:end]
        cands = detail["candidates"]
        lines = {"threshold": f"threshold = {thr:.6g}      # critical level {detail['level']:.4g} x margin "
                              f"{margin:g}, campaign {campaign.name}",
                 "persistence": f"persistence = {pers}" + ("     # persistence -> threshold: " + ", ".join(
                     f"{n} -> {v:.3g}" for n, v in cands.items()) if len(cands) > 1 else "")}
        for key, line in lines.items():
            body, hits = re.subn(rf"^{key}\s*=.*$", line, body, count=1, flags=re.M)
            if not hits:
                body = line + "\n" + body
        if "noise_level" in detail:
            body, hits = re.subn(r"^(noise\s*=\s*\{[^}\n]*\blevel\s*=\s*)[^,}\s]+",
                                 rf"\g<1>{detail['noise_level']:.6g}", body, count=1, flags=re.M)
            if not hits:
                raise ThresholdError(f"{config_path}: [fdi.residuals.{name}] has no one-line "
                                     "'noise = {{ level = ..., window = ... }}' to update")
        for key in ("gain", "rate_gain", "scale"):
            if key in detail:
                body, hits = re.subn(rf"^(adaptive\s*=\s*\{{[^}}\n]*[{{,\s]{key}\s*=\s*)[^,}}\s]+",
                                     rf"\g<1>{detail[key]:.6g}", body, count=1, flags=re.M)
                if not hits:
                    raise ThresholdError(f"{config_path}: [fdi.residuals.{name}] has no one-line "
                                         f"'adaptive = {{ ..., {key} = ... }}' to update")
        text = text[:start] + body + text[end:]
    seeds = list(campaign.seeds)
    line = (f"{PROVENANCE} {json.dumps({'campaign': campaign.name, 'spec': str(campaign.path), 'seeds': seeds, 'margin': margin})}\n"
            "# [fdi.residuals.*] below were designed by `tvcfdi thresholds` from that campaign's fault-free\n"
            "# time (docs/campaign-format.md); evaluate with other seeds.\n")
    text = re.sub(rf"^{re.escape(PROVENANCE)}.*\n(#.*\n){{0,2}}", "", text, flags=re.M)
    write_atomic(Path(out_path), (line + text).encode())   # whole or not at all


def training_seeds(config_path):
    """The seeds the configuration's thresholds were designed on (empty if none recorded)."""
    for ln in Path(config_path or DEFAULT_CONFIG).read_text().splitlines():
        if ln.startswith(PROVENANCE):
            try:
                return set(json.loads(ln[len(PROVENANCE):])["seeds"])
            except (ValueError, KeyError, TypeError):
                return set()
    return set()
