"""``DIR/report.html``: a campaign's results on one self-contained page.

No JavaScript, no external URL: inline CSS, figures as base64 PNG
(matplotlib's object API on the Agg canvas, no pyplot state), every text
HTML-escaped (fault labels come from user files). The page holds

* the header: campaign, firmware digest, arithmetic, seeds, detect window, totals;
* per case: runs, failures, fault-free time, false alarms, the false-alarm
  rate ``n / T`` (per hour) and its one-sided 95 % upper bound, inhibited time;
  per fault label: trials, detected, isolated, wrong isolations, median/max
  delays, coverage (see :mod:`tvcfdi.campaign.summary`);
* the false-alarm episodes (the first :data:`MAX_EPISODES`) and failed runs;
* a confusion matrix of each trial's first verdict against the injected label;
* histograms of the detection and isolation delays per label;
* detection and isolation probability against fault size for swept cases,
  with Wilson 95 % intervals;
* the detectability map (``summary["detectability"]``): per fault, the
  smallest magnitude isolated (and detected) for >= 90 % of the time spent in
  each operating region, as heat maps;
* the trade-off curve (``summary["roc"]``): false alarms and detection per
  fault and magnitude as every threshold is scaled, as a table and figures;
* the worst runs (at most :data:`WORST_RUNS`), re-simulated deterministically
  and re-evaluated by the same generated C: ``|r_i| / t_i`` per bank, fault
  windows shaded, the bank's alarm marked.

The output depends only on the campaign, its rows and the firmware (no
timestamps), so a resumed campaign's report equals an uninterrupted one's.
"""
from __future__ import annotations

import base64
import html
import io
import math
from pathlib import Path

import numpy as np

from codegen.discrete.evaluation import DETECTED, ISOLATED, NOT_ISOLABLE, status_field

from tvcfdi.bench import load_bench
from tvcfdi.campaign.detectability import AXES as _MAP_AXES
from tvcfdi.campaign.execution import evaluator, run_inputs
from tvcfdi.campaign.metrics import bank_views, fault_target, normalised
from codegen.config.files import write_atomic
from tvcfdi.campaign.summary import DETECTION_RATE

MAX_EPISODES = 100          # false-alarm episodes listed
MAX_ROC_FIGURES = 12        # fault groups drawn in the trade-off figure
MAX_ERRORS = 20             # failed runs listed
WORST_RUNS = 4              # runs re-simulated and plotted
PLOT_POINTS = 1500          # points per plotted line (bucket maxima)
DPI = 80
COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
           "tab:gray", "tab:olive", "tab:cyan")
FAULT_SHADES = ("tab:red", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive")

CSS = """
body{font-family:sans-serif;margin:1.5em;max-width:1200px;color:#222}
h1{font-size:1.5em}h2{font-size:1.2em;margin-top:1.6em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:.5em 0;font-size:.85em}
th,td{border:1px solid #ccc;padding:2px 6px;text-align:right}
th{background:#f0f0f0}td.l,th.l{text-align:left}
tr.total td{font-weight:bold;background:#fafafa}
.note{color:#555;font-size:.85em}img{max-width:100%;display:block;margin:.5em 0}
code{font-size:.9em}
"""


def _e(x):
    return html.escape(str(x), quote=True)


def _tex(s):
    """Text for matplotlib: no mathtext from a user's ``$``."""
    return str(s).replace("$", r"\$")


def _num(x, fmt="{:.3g}"):
    return "&ndash;" if x is None or (isinstance(x, float) and math.isnan(x)) else _e(fmt.format(x))


def _pct(k, n):
    return f"{k} ({100.0 * k / n:.0f} %)" if n else str(k)


def png_bytes(fig):
    """The figure as a small, byte-stable PNG: rendered by Agg at :data:`DPI`,
    reduced to a 128-colour palette (no metadata)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image

    fig.set_dpi(DPI)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    img = Image.frombuffer("RGBA", canvas.get_width_height(), canvas.buffer_rgba(), "raw", "RGBA", 0, 1)
    buf = io.BytesIO()
    img.convert("RGB").quantize(colors=128, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(
        buf, format="PNG")
    return buf.getvalue()


def _img(fig, alt):
    """The figure as an inline PNG ``<img>``."""
    data = base64.b64encode(png_bytes(fig)).decode("ascii")
    return f'<img src="data:image/png;base64,{data}" alt="{_e(alt)}">'


def _figure(w, h):
    from matplotlib.figure import Figure
    return Figure(figsize=(w, h), layout="constrained")


def _table(head, body, left=1, total=None):
    """An HTML table; cells are already-escaped HTML; the first ``left`` columns left-aligned."""
    def row(cells, tag):
        return "".join(f'<{tag}{" class=l" if i < left else ""}>{c}</{tag}>' for i, c in enumerate(cells))
    out = ["<table>"] + ([f"<tr>{row(head, 'th')}</tr>"] if head else [])
    out += [f"<tr>{row(r, 'td')}</tr>" for r in body]
    if total is not None:
        out.append(f'<tr class=total>{row(total, "td")}</tr>')
    out.append("</table>")
    return "".join(out)


def _seeds_text(seeds):
    s = list(seeds)
    if len(s) > 2 and s == list(range(s[0], s[0] + len(s))):
        return f"{s[0]}&ndash;{s[-1]} ({len(s)} seeds)"
    shown = ", ".join(str(x) for x in s[:20])
    return shown + (f", &hellip; ({len(s)} seeds)" if len(s) > 20 else f" ({len(s)} seeds)")


def _label_keys(rows):
    """Trial -> row key of the confusion matrix: the label, with its axis when
    one label is injected on several axes."""
    axes = {}
    for r in rows:
        for f in r["faults"]:
            axes.setdefault(f["label"], set()).add(f["axis"])
    return lambda f: f["label"] if len(axes[f["label"]]) == 1 else f"{f['label']} ({f['axis']})"


# ---------------------------------------------------------------- sections

def _header(campaign, summary, bench):
    t = summary["totals"]
    ff = t["fault_free_s"]
    items = [("campaign", _e(campaign.name)), ("spec", f"<code>{_e(campaign.path)}</code>"),
             ("configuration", f"<code>{_e(bench.path)}</code>"),
             ("firmware digest", f"<code>{_e(summary['firmware_digest'])}</code>"),
             ("arithmetic", _e(summary["arith"])), ("seeds", _seeds_text(summary["seeds"])),
             ("detect window", f"{_num(summary['detect_window_s'], '{:g}')} s"),
             ("recovery after a fault", f"{_num(campaign.recovery_s, '{:g}')} s"),
             ("runs", f"{t['runs']} in {len(campaign.cases)} cases, {t['failed']} failed"),
             ("fault-free time", f"{_num(ff, '{:.1f}')} axis-s ({_num(ff / 3600.0, '{:.2f}')} h)"),
             ("false alarms", f"{t['false_alarms']}: {_num(t['far_per_h'])} /h, 95 % upper bound "
                              f"{_num(t['far_upper_95_per_h'])} /h")]
    out = [f"<h1>Campaign {_e(campaign.name)}</h1>"]
    if campaign.description:
        out.append(f"<p>{_e(campaign.description)}</p>")
    out.append(_table(None, [[f"<b>{k}</b>", v] for k, v in items], left=2))
    md = summary.get("min_detectable") or {}
    if md:
        units = {}
        for c in campaign.cases:
            if c.swept:
                units[c.swept[0]] = units[f"{c.base}/{c.swept[0]}"] = c.swept[2]
        out.append(f"<p>Smallest swept magnitude from which every larger one is detected in "
                   f"&ge; {100 * DETECTION_RATE:.0f} % of trials:</p>")
        out.append(_table(["fault", "min. detectable"],
                          [[_e(k), "none" if v is None else f"{_num(v, '{:g}')} {_e(units.get(k, ''))}"]
                           for k, v in md.items()]))
    return "\n".join(out)


def _case_tables(campaign, summary):
    cases = summary["cases"]
    body = []
    for c in campaign.cases:
        s = cases[c.name]
        body.append([_e(c.name), str(s["runs"]), str(s["failed"]), _num(s["fault_free_s"], "{:.1f}"),
                     str(s["false_alarms"]), _num(s["far_per_h"]), _num(s["far_upper_95_per_h"]),
                     _num(s["inhibited_s"], "{:.2f}")])
    t = summary["totals"]
    total = ["all", str(t["runs"]), str(t["failed"]), _num(t["fault_free_s"], "{:.1f}"), str(t["false_alarms"]),
             _num(t["far_per_h"]), _num(t["far_upper_95_per_h"]),
             _num(sum(s["inhibited_s"] for s in cases.values()), "{:.2f}")]
    out = ["<h2>Cases</h2>",
           _table(["case", "runs", "failed", "fault-free (axis-s)", "false alarms", "FAR (/h)",
                   "FAR 95 % upper (/h)", "inhibited (bank-s)"], body, total=total),
           "<p class=note>Fault-free time: after the warm-up, no fault active on the axis nor stopped within "
           "the recovery time. FAR upper bound: one-sided 95 % Poisson bound (about 3/T with no event).</p>"]
    body = []
    for c in campaign.cases:
        for label, f in cases[c.name]["faults"].items():
            n = f["trials"]
            dd, di = f["detect_delay_ms"], f["isolate_delay_ms"]
            body.append([_e(c.name), _e(label), str(n), _pct(f["detected"], n), _pct(f["isolated"], n),
                         str(f["wrong_isolations"]), _num(dd["median"], "{:.0f}"), _num(dd["max"], "{:.0f}"),
                         _num(di["median"], "{:.0f}"), _num(di["max"], "{:.0f}"),
                         _num(100.0 * f["coverage"], "{:.1f}"),
                         _num(f.get("peak_ratio", {}).get("median"), "{:.2f}")])
    if body:
        out += ["<h2>Faults</h2>",
                _table(["case", "fault", "trials", "detected", "isolated", "wrong isol.", "detect median (ms)",
                        "detect max (ms)", "isolate median (ms)", "isolate max (ms)", "coverage (%)",
                        "peak / threshold (median)"],
                       body, left=2),
                f"<p class=note>Detected / isolated: within {campaign.detect_window_s:g} s of the onset. "
                "Wrong isolation: while the fault is active, a bank of its axis isolates a fault that is not "
                "active. Coverage: fraction of the fault's active samples in which its bank alarms. Peak: "
                "max |r| / threshold over the fault's active samples and its bank's residuals.</p>"]
    return "\n".join(out)


def _episodes(campaign, rows):
    order = {c.name: i for i, c in enumerate(campaign.cases)}
    eps = sorted(((order.get(r["case"], len(order)), r["seed"], e["start_s"], e["axis"], e["bank"], r["case"], e)
                  for r in rows if r["ok"] for e in r["false_alarms"]), key=lambda x: x[:5])
    out = ["<h2>False-alarm episodes</h2>"]
    if not eps:
        out.append("<p>None.</p>")
        return "\n".join(out)
    body = [[_e(case), str(seed), _e(e["axis"]), _e(e["bank"]),
             f"{e['start_s']:.3f}&ndash;{e['end_s']:.3f}", _e(", ".join(e["residuals"])), _e(e["verdict"])]
            for _, seed, _, _, _, case, e in eps[:MAX_EPISODES]]
    if len(eps) > MAX_EPISODES:
        out.append(f"<p>The first {MAX_EPISODES} of {len(eps)} episodes (by case, seed, time).</p>")
    out.append(_table(["case", "seed", "axis", "bank", "time (s)", "residuals fired", "verdict"], body, left=7))
    return "\n".join(out)


def _failures(rows):
    bad = [r for r in rows if not r["ok"]]
    if not bad:
        return ""
    body = [[_e(r["case"]), str(r["seed"]), _e(r["error"])] for r in bad[:MAX_ERRORS]]
    head = f"<h2>Failed runs</h2><p>{len(bad)} runs raised" + (
        f"; the first {MAX_ERRORS}:" if len(bad) > MAX_ERRORS else ":") + "</p>"
    return head + _table(["case", "seed", "error"], body, left=3)


def _isolated_name(banks, f):
    """The verdict that names fault record ``f`` correctly, or None when no bank can."""
    tg = fault_target(banks, f["axis"], f["signal"])
    return None if tg is None else f"isolated: {banks[tg[0]].faults[tg[1]]}"


def _verdict_kind(banks, f, run_faults):
    """correct | other (names another fault active on the axis then) | wrong | partial | missed."""
    v = f["first_verdict"]
    if v == "missed":
        return "missed"
    if v == _isolated_name(banks, f):
        return "correct"
    if not v.startswith("isolated") or v.endswith("(or several)"):
        return "partial"
    at = f["start_s"] + (f["detect_ms"] or 0.0) / 1000.0
    for g in run_faults:
        if (g is not f and g["axis"] == f["axis"] and g["start_s"] <= at
                and (g["stop_s"] is None or g["stop_s"] > at) and _isolated_name(banks, g) == v):
            return "other"
    return "wrong"


_KIND_RGB = {"correct": "40,160,60", "other": "60,120,220", "wrong": "220,50,40", "partial": "230,160,20",
             "missed": "120,120,120"}


def _confusion(rows, banks):
    """First verdict of each trial (rows: injected label, columns: verdict), coloured by kind."""
    key = _label_keys(rows)
    counts = {}
    for r in rows:
        if not r["ok"]:
            continue
        for f in r["faults"]:
            cell = counts.setdefault(key(f), {}).setdefault(f["first_verdict"], {})
            kind = _verdict_kind(banks, f, r["faults"])
            cell[kind] = cell.get(kind, 0) + 1
    if not counts:
        return ""
    verdicts = {v for c in counts.values() for v in c}
    rank = lambda v: (0 if v.startswith("isolated") else 1 if v == "not_isolable" else 2 if v == "detected"
                      else 3 if v == "missed" else 4, v)
    cols = sorted(verdicts, key=rank)
    body = []
    for k in sorted(counts):
        n = sum(sum(c.values()) for c in counts[k].values())
        cells = [_e(k), str(n)]
        for v in cols:
            cell = counts[k].get(v)
            if not cell:
                cells.append("")
                continue
            m = sum(cell.values())
            kind = max(_KIND_RGB, key=lambda x: cell.get(x, 0))   # the most frequent; ties: _KIND_RGB order
            cells.append(f'<span style="display:block;background:rgba({_KIND_RGB[kind]},'
                         f'{0.15 + 0.6 * m / n:.2f})">{m}</span>')
        body.append(cells)
    return "\n".join([
        "<h2>First verdicts</h2>",
        "<p class=note>Each trial's first alarm state of the fault's bank within the detect window, against the "
        "injected fault. Green: the correct isolation; blue: another fault active on the axis at that time; "
        "red: a fault that is not active; amber: detected, not isolable or several; grey: missed.</p>",
        _table(["injected", "trials"] + [_e(v) for v in cols], body)])


# ---------------------------------------------------------------- figures

def _trials_by_label(rows):
    key = _label_keys(rows)
    out = {}
    for r in rows:
        if r["ok"]:
            for f in r["faults"]:
                out.setdefault(key(f), []).append(f)
    return dict(sorted(out.items()))


def _delay_figure(rows, window_s):
    trials = _trials_by_label(rows)
    if not trials:
        return ""
    fig = _figure(11, 3.6)
    axs = fig.subplots(1, 2)
    bins = np.linspace(0.0, 1000.0 * window_s, 26)
    for ax, field, what in ((axs[0], "detect_ms", "detection"), (axs[1], "isolate_ms", "isolation")):
        data, names, colours = [], [], []
        for i, (label, ts) in enumerate(trials.items()):
            d = [t[field] for t in ts if t[field] is not None]
            data.append(d)
            names.append(_tex(f"{label} ({len(d)}/{len(ts)})"))
            colours.append(COLOURS[i % len(COLOURS)])
        if any(data):
            ax.hist(data, bins=bins, stacked=True, color=colours, label=names)
            ax.legend(fontsize=7, title=f"{what}s / trials", title_fontsize=7)
        else:
            ax.text(0.5, 0.5, f"no {what} in any trial", ha="center", va="center", transform=ax.transAxes)
        ax.set_xlabel(f"{what} delay (ms)")
        ax.set_ylabel("trials")
        ax.set_xlim(bins[0], bins[-1])
        ax.grid(True, lw=0.3)
    fig.suptitle(f"Delays after the fault onset (within the {window_s:g} s window), per fault", fontsize=10)
    return "<h2>Delays</h2>\n" + _img(fig, "detection and isolation delay histograms")


def _wilson(k, n, z=1.959964):
    """95 % Wilson score interval of a proportion ``k / n``."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, c - h), min(1.0, c + h)


def _sweep_groups(campaign):
    groups = {}
    for c in campaign.cases:
        if c.swept:
            label, value, unit = c.swept
            groups.setdefault((c.base, label, unit), []).append((value, c.name))
    return {k: sorted(v) for k, v in groups.items()}


def sweep_figure(campaign, summary):
    """Detection and isolation probability against fault size, one panel per sweep (a Figure or None)."""
    groups = _sweep_groups(campaign)
    if not groups:
        return None
    ncol = min(3, len(groups))
    nrow = math.ceil(len(groups) / ncol)
    fig = _figure(max(5.5, 4.2 * ncol), 3.2 * nrow)
    axs = np.atleast_1d(fig.subplots(nrow, ncol)).ravel()
    for ax, ((base, label, unit), points) in zip(axs, groups.items()):
        x = np.array([v for v, _ in points])
        for field, colour in (("detected", "tab:blue"), ("isolated", "tab:green")):
            p, lo, hi = [], [], []
            for _, case in points:
                f = summary["cases"][case]["faults"].get(label, {"trials": 0, field: 0})
                n, k = f["trials"], f[field]
                p.append(k / n if n else math.nan)
                a, b = _wilson(k, n)
                lo.append(a)
                hi.append(b)
            ax.fill_between(x, lo, hi, color=colour, alpha=0.15, lw=0)
            ax.plot(x, p, marker="o", ms=4, color=colour, label=field)
        ax.axhline(DETECTION_RATE, color="k", ls=":", lw=0.8)
        if x.min() > 0 and x.max() / x.min() >= 10:
            ax.set_xscale("log")
        ax.set_ylim(-0.03, 1.03)
        ax.set_xlabel(_tex(f"magnitude ({unit})" if unit else "magnitude"))
        ax.set_ylabel("probability")
        ax.set_title(_tex(base if label == base else f"{base}: {label}"), fontsize=9)
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=7, loc="lower right")
    for ax in axs[len(groups):]:
        ax.set_visible(False)
    fig.suptitle(f"Detected / isolated within {campaign.detect_window_s:g} s", fontsize=10)
    return fig


def _sweep_section(campaign, summary):
    fig = sweep_figure(campaign, summary)
    if fig is None:
        return ""
    return ("<h2>Detection against fault size</h2>\n" + _img(fig, "detection probability against fault size")
            + f"<p class=note>Fraction of trials detected / isolated within {campaign.detect_window_s:g} s of "
            f"the onset, per swept magnitude; bands: 95 % Wilson intervals; dotted: {100 * DETECTION_RATE:.0f} "
            "%.</p>")


def _cell_text(v):
    return "" if v is None else f"{v:g}"


def detectability_figure(key, entry):
    """Heat maps of one fault group's ``detectability`` entry: per map, the
    smallest magnitude isolated and detected (>= 90 % of the time in the cell);
    grey: no data, red: not even the largest magnitude (a Figure)."""
    from matplotlib.colors import LogNorm, Normalize

    maps = entry["maps"]
    mags = [m for m in entry["magnitudes"] if m is not None]
    positive = all(m > 0 for m in mags)
    norm = (LogNorm(min(mags), max(mags)) if positive and max(mags) > min(mags)
            else Normalize(min(mags) - 1e-9, max(mags) + 1e-9))
    fig = _figure(5.2 * 2, 3.3 * len(maps))
    axs = np.atleast_2d(fig.subplots(len(maps), 2))
    for row, (name, mp) in zip(axs, ((n, maps[n]) for n in ("beta_rate", "beta_current") if n in maps)):
        seconds = np.asarray(mp["seconds"], float).sum(axis=0)
        for ax, what in zip(row, ("isolated", "detected")):
            best = mp[f"smallest_{what}"]
            nx, ny = len(mp["x_edges"]), len(mp["y_edges"])
            val = np.full((ny, nx), np.nan)
            for i in range(nx):
                for j in range(ny):
                    if best[i][j] is not None:
                        val[j, i] = best[i][j]
            ax.imshow(np.where(seconds.T > 0, 1.0, np.nan), cmap="Greys", vmin=0, vmax=5, origin="lower",
                      aspect="auto")
            im = ax.imshow(val, cmap="viridis", norm=norm, origin="lower", aspect="auto")
            dark = lambda v: norm(v) < 0.6  # noqa: E731
            has = [[any(mp[what][k][i][j] is not None for k in range(len(mags))) for j in range(ny)]
                   for i in range(nx)]
            for i in range(nx):
                for j in range(ny):
                    if has[i][j] and best[i][j] is None:
                        ax.add_patch(_rect(i, j))
                        ax.text(i, j, "blind", ha="center", va="center", fontsize=7, color="white")
                    elif best[i][j] is not None:
                        ax.text(i, j, _cell_text(best[i][j]), ha="center", va="center", fontsize=7,
                                color="white" if dark(best[i][j]) else "black")
            xs = [f"{e:g}" for e in mp["x_edges"]]
            ys = [f"{e:g}" for e in mp["y_edges"]]
            ax.set_xticks(range(nx), [f"{a}-{b}" for a, b in zip(xs, xs[1:])] + [f">{xs[-1]}"], fontsize=7)
            ax.set_yticks(range(ny), [f"{a}-{b}" for a, b in zip(ys, ys[1:])] + [f">{ys[-1]}"], fontsize=7)
            ax.set_xlabel(dict((a[0], a[2]) for a in _MAP_AXES)[mp["x"]], fontsize=8)
            ax.set_ylabel(dict((a[0], a[2]) for a in _MAP_AXES)[mp["y"]], fontsize=8)
            ax.set_title(_tex(f"smallest {what} ({entry['unit']})"), fontsize=9)
            bar = fig.colorbar(im, ax=ax, shrink=0.8, ticks=mags)
            bar.ax.set_yticklabels([f"{m:g}" for m in mags])
            bar.ax.minorticks_off()
            bar.ax.tick_params(labelsize=7)
    fig.suptitle(_tex(f"{key}: smallest fault {', '.join(entry['banks'])} reports for >= "
                      f"{100 * entry['rate']:.0f} % of the time in each region"), fontsize=10)
    return fig


def _rect(i, j):
    from matplotlib.patches import Rectangle
    return Rectangle((i - 0.5, j - 0.5), 1, 1, color="tab:red", lw=0)


def _detectability_section(summary):
    entries = summary.get("detectability") or {}
    if not entries:
        return ""
    out = ["<h2>Detectability map</h2>",
           f"<p class=note>Per fault and operating region of its axis (true |beta|, |d beta/dt| and, for a "
           f"current fault, the motor current |i|), the smallest magnitude from which on every larger one the "
           f"fault's bank isolates it (left) / alarms (right) for &ge; {100 * DETECTION_RATE:.0f} % of the "
           f"time spent there, pooled over the trials, counted from the detect window after the onset to the "
           f"fault's end; a region needs {next(iter(entries.values()))['min_seconds']:g} s of a magnitude's "
           "trials to count. Red: blind up to the largest magnitude tried; grey: visited, not by every "
           "magnitude; white: not visited.</p>"]
    for key, entry in entries.items():
        out.append(f"<h3>{_e(key)}</h3>")
        out.append(_img(detectability_figure(key, entry), f"detectability map of {key}"))
    return "\n".join(out)


def roc_figure(summary, keys):
    """Per fault group of ``keys``, against the threshold scale: the detected
    fraction per magnitude with the campaign's false-alarm rate (observed and
    its 95 % upper bound, right axis), and the median detection delay (a Figure)."""
    r = summary["roc"]
    scales = np.asarray(r["scales"])
    nan = lambda xs: np.asarray([np.nan if v is None else v for v in xs], float)  # noqa: E731
    far, bound = nan(r["far_per_h"]), nan(r["far_upper_95_per_h"])
    fig = _figure(11, 2.9 * len(keys))
    axs = np.atleast_2d(fig.subplots(len(keys), 2))
    for (a, b), key in zip(axs, keys):
        f = r["faults"][key]
        for i, (m, n) in enumerate(zip(f["magnitudes"], f["trials"])):
            colour = COLOURS[i % len(COLOURS)]
            name = _tex("-" if m is None else f"{m:g} {f['unit']}")
            a.plot(scales, np.asarray(f["detected"][i], float) / n, marker="o", ms=3, color=colour, label=name)
            b.plot(scales, nan(f["detect_delay_ms_median"][i]), marker="o", ms=3, color=colour, label=name)
        fa = a.twinx()
        fa.plot(scales, far, color="0.4", lw=1.0, label="false alarms /h")
        fa.plot(scales, bound, color="0.4", lw=0.8, ls="--", label="95 % upper bound")
        fa.set_yscale("symlog", linthresh=1.0)
        fa.set_ylabel("false alarms per hour", fontsize=8, color="0.3")
        fa.tick_params(labelsize=7, colors="0.3")
        fa.legend(fontsize=6, loc="center right")
        for ax in (a, b):
            ax.axvline(1.0, color="k", ls=":", lw=0.8)
            ax.set_xlabel("scale on every threshold", fontsize=8)
            ax.grid(True, lw=0.3)
        a.set_ylim(-0.03, 1.03)
        a.set_ylabel("detected within the window", fontsize=8)
        a.set_title(_tex(key), fontsize=9)
        a.legend(fontsize=6, loc="lower left")
        b.set_ylabel("median detection delay (ms)", fontsize=8)
    fig.suptitle("Every threshold scaled: detection and false alarms (from the stored runs)", fontsize=10)
    return fig


def _roc_section(summary):
    r = summary.get("roc")
    if not r:
        return ""
    scales = r["scales"]
    head = ["", *[f"&times;{s:g}" for s in scales]]
    body = [["false-alarm stretches", *[str(k) for k in r["false_alarm_stretches"]]],
            ["FAR (/h)", *[_num(v) for v in r["far_per_h"]]],
            ["FAR 95 % upper (/h)", *[_num(v) for v in r["far_upper_95_per_h"]]]]
    for key, f in r["faults"].items():
        for m, n, det in zip(f["magnitudes"], f["trials"], f["detected"]):
            size = "" if m is None else f" {m:g} {f['unit']}"
            body.append([_e(f"{key}{size}: detected of {n}"), *[str(k) for k in det]])
    out = ["<h2>Trade-off: thresholds scaled</h2>",
           "<p class=note>Every threshold (floor and adaptive terms; noise tests keep their levels) times the "
           "scale, from the stored runs without simulating again. False-alarm stretches: fault-free "
           f"stretches in which a bank alarms, over {_num(r['fault_free_s'], '{:.1f}')} axis-s (at &times;1 the "
           f"firmware counted {r['false_alarms_at_1']} episodes). Detected: within the detect window, the "
           "counters of the fault's bank starting from 0 at the onset. Isolation is not rescaled "
           "(docs/campaign-format.md states the approximations).</p>",
           _table(head, body)]
    keys = list(r["faults"])[:MAX_ROC_FIGURES]
    if keys:
        out.append(_img(roc_figure(summary, keys), "detection against false alarms as the thresholds are scaled"))
        if len(r["faults"]) > MAX_ROC_FIGURES:
            out.append(f"<p class=note>Figures of the first {MAX_ROC_FIGURES} of {len(r['faults'])} faults.</p>")
    return "\n".join(out)


def _cases_first(queue):
    """``queue`` reordered: the first entry of each case, then the others (each in order)."""
    seen, head, tail = set(), [], []
    for x in queue:
        (tail if x[-2]["case"] in seen else head).append(x)
        seen.add(x[-2]["case"])
    return head + tail


def worst_runs(campaign, rows, n=WORST_RUNS):
    """Up to ``n`` runs worth a look, ``[(row, reason)]``: taken in turn from
    the runs with most false alarms, with wrong isolations, with missed
    faults (in the cases that usually detect them first) and with the highest
    fault-free critical level / threshold; each run once."""
    order = {c.name: i for i, c in enumerate(campaign.cases)}
    ok = sorted((r for r in rows if r["ok"]), key=lambda r: (order.get(r["case"], len(order)), r["seed"]))
    rate = {}
    for r in ok:
        for f in r["faults"]:
            d = rate.setdefault((r["case"], f["label"]), [0, 0])
            d[0] += f["detect_ms"] is not None
            d[1] += 1
    fa = [(-len(r["false_alarms"]), i, r, f"{len(r['false_alarms'])} false alarm(s)")
          for i, r in enumerate(ok) if r["false_alarms"]]
    wrong, missed, crit = [], [], []
    for i, r in enumerate(ok):
        for f in r["faults"]:
            if f["wrong_isolation"]:
                wrong.append((-len(f["wrong_names"]), i, r,
                              f"{f['label']}: wrong isolation ({', '.join(f['wrong_names'])})"))
            if f["detect_ms"] is None:
                d, m = rate[(r["case"], f["label"])]
                missed.append((-d / m, -f["peak_ratio"], i, r, f"{f['label']} missed "
                               f"({d} of {m} trials of the case detected; peak {f['peak_ratio']:.2f} x threshold)"))
        if r["peaks"]:
            p = max(r["peaks"], key=lambda p: p["critical_ratio"])
            crit.append((-p["critical_ratio"], i, r, f"fault-free critical level {p['critical_ratio']:.2f} x "
                                                    f"threshold ({p['axis']} {p['residual']})"))
    queues = [_cases_first(sorted(q, key=lambda x: x[:-2])) for q in (fa, wrong, missed, crit)]
    picked, seen = [], set()
    while len(picked) < n and any(queues):
        for q in queues:
            while q:
                *_, r, why = q.pop(0)
                if (r["case"], r["seed"]) not in seen:
                    seen.add((r["case"], r["seed"]))
                    picked.append((r, why))
                    break
            if len(picked) == n:
                break
    return picked


def _envelope(t, a, points=None):
    """Bucket maxima of ``a`` (n, m) along time, so peaks survive the decimation."""
    points = points or PLOT_POINTS
    step = max(1, math.ceil(a.shape[0] / points))
    m = a.shape[0] // step * step
    head = a[:m].reshape(-1, step, a.shape[1]).max(axis=1)
    if m < a.shape[0]:
        head = np.vstack([head, a[m:].max(axis=0)])
    return t[::step][:head.shape[0]], head


def run_figure(case, residuals, status, banks, dt, title, thresholds=None):
    """``|r_i| / t_i`` per bank of one run (``thresholds``: adaptive traces, see
    :func:`~tvcfdi.campaign.metrics.normalised`), fault windows shaded, alarms marked (a Figure).
    Banks shown: those of the axes the case moves or faults, or where a bank alarms."""
    ratios = normalised(banks, residuals, thresholds)
    state = status_field(np.asarray(status, np.uint32), "state")
    alarms = (state == DETECTED) | (state == ISOLATED) | (state == NOT_ISOLABLE)
    shown = set(case.axes) | {f.axis for f in case.scenario.faults}
    shown |= {b.axis for b in banks if alarms[:, b.status_col].any()}
    banks = [b for b in banks if b.axis in shown]
    n = residuals.shape[0]
    t = np.arange(n) * dt
    fig = _figure(11, 1.9 * len(banks) + 0.6)
    axs = np.atleast_1d(fig.subplots(len(banks), 1, sharex=True))
    for ax, b in zip(axs, banks):
        ratio = ratios[:, list(b.residual_cols)]
        td, rd = _envelope(t, ratio)
        for j, name in enumerate(b.residuals):
            ax.plot(td, rd[:, j], lw=0.7, color=COLOURS[j % len(COLOURS)], label=name)
        ax.axhline(1.0, color="r", ls="--", lw=0.8, label="threshold")
        for i, f in enumerate(case.scenario.faults):
            if f.axis == b.axis and f.start_s < t[-1] + dt:
                ax.axvspan(f.start_s, min(f.stop_s, t[-1] + dt), color=FAULT_SHADES[i % len(FAULT_SHADES)],
                           alpha=0.13, lw=0, label=_tex(f"fault {f.label or f.signal}"))
        alarm = alarms[:, b.status_col]
        if alarm.any():
            ax.fill_between(t, 0.93, 1.0, where=alarm, transform=ax.get_xaxis_transform(), color="k", lw=0,
                            step="post", label="bank alarms")
        peak = float(np.nanmax(rd)) if np.isfinite(rd).any() else 0.0
        top = min(max(1.5, 1.1 * peak), 4.0)
        ax.set_ylim(0, top)
        if peak > top:
            ax.text(0.995, 0.85, f"clipped, peak {peak:.1f}", ha="right", fontsize=7, transform=ax.transAxes)
        ax.set_ylabel(f"{b.axis} {b.name}\n|r| / threshold", fontsize=8)
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=6, loc="upper left", ncol=3)
    axs[-1].set_xlabel("time (s)")
    axs[-1].set_xlim(0, t[-1] + dt)
    fig.suptitle(_tex(title), fontsize=10)
    return fig


def _worst_section(campaign, rows, fw, bench):

    picked = worst_runs(campaign, rows)
    if not picked:
        return ""
    cases = {c.name: c for c in campaign.cases}
    banks = bank_views(fw.design)
    out = ["<h2>Worst runs</h2>",
           "<p class=note>Re-simulated with the run's seed and evaluated by the same generated C. Each panel: "
           "|r| / threshold of one bank's residuals (bucket maxima), the threshold at 1, injected faults "
           "shaded, and a black band where the bank alarms (detected, isolated or not isolable).</p>"]
    for r, why in picked:
        case = cases[r["case"]]
        title = f"{case.name}, seed {r['seed']}: {why}"
        try:
            residuals, status, thresholds = evaluator(fw)(run_inputs(case, r["seed"], fw, bench.twin))
        except Exception as exc:  # the report still shows everything else
            out.append(f"<p>{_e(title)}: could not be re-simulated ({_e(type(exc).__name__)}: {_e(exc)})</p>")
            continue
        out.append(f"<h3>{_e(title)}</h3>")
        out.append(_img(run_figure(case, residuals, status, banks, fw.design.sample_time, title, thresholds),
                        f"residuals of {case.name} seed {r['seed']}"))
    return "\n".join(out)


def render_report(campaign, summary, rows, fw, bench):
    """The report page as a string (see the module docstring); rows of cases
    not in ``campaign`` are ignored, as in the summary. ``bench``: the
    :class:`~tvcfdi.bench.Bench` (or its path) the worst runs are re-simulated on."""
    bench = load_bench(bench)
    names = {c.name for c in campaign.cases}
    rows = [r for r in rows if r["case"] in names]
    banks = bank_views(fw.design)
    body = [_header(campaign, summary, bench), _case_tables(campaign, summary), _failures(rows),
            _episodes(campaign, rows), _confusion(rows, banks), _delay_figure(rows, campaign.detect_window_s),
            _sweep_section(campaign, summary), _detectability_section(summary), _roc_section(summary),
            _worst_section(campaign, rows, fw, bench)]
    return ("<!DOCTYPE html>\n<html lang=en><head><meta charset=utf-8>"
            f"<title>Campaign {_e(campaign.name)}</title><style>{CSS}</style></head><body>\n"
            + "\n".join(b for b in body if b) + "\n</body></html>\n")


def write_report(out, campaign, summary, rows, fw, bench):
    """Write ``out/report.html`` (atomically); returns its path."""
    path = Path(out) / "report.html"
    write_atomic(path, render_report(campaign, summary, rows, fw, bench).encode("utf-8"))
    return path
