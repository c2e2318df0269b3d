"""A campaign's results as flat tables a notebook reads: ``DIR/tables/NAME.parquet``.

One row per run, fault trial, false-alarm episode, residual peak, critical
level, map bin and ROC point; plain columns only (no nested lists), each
with its unit and description in the Parquet field metadata (``unit``,
``description``) and the table's name, description, campaign and digests
in the schema metadata. They are rewritten whole at the end of every
``tvcfdi campaign`` (the runs/ parts stay the resumable store). The columns
are :data:`TABLES`; docs/campaign-format.md lists the same (a test keeps
them equal)::

    import pandas as pd                      # pip install -e ".[analysis]"
    faults = pd.read_parquet("DIR/tables/faults.parquet")
    faults.groupby(["label", "magnitude"]).detect_ms.median()
"""
from __future__ import annotations

import json
import math

import pyarrow as pa
import pyarrow.parquet as pq

from tvcfdi.campaign.detectability import AXES
from tvcfdi.campaign.metrics import ROC_SCALES
from codegen.config.files import write_atomic

S, I, F, B = pa.string(), pa.int64(), pa.float64(), pa.bool_()
_RUN = [("case", S, "", "case name (NAME@VALUE for one magnitude of a swept case)"),
        ("seed", I, "", "seed of the run")]
_FAULT_KEY = _RUN + [("fault", I, "", "index of the fault in the case's fault list")]

#: name -> (description, [(column, type, unit, description)])
TABLES = {
    "runs": ("one row per run", _RUN + [
        ("base", S, "", "case name before a magnitude sweep's expansion"),
        ("experiment", S, "", "profile: step, sine, mission or a CSV file"),
        ("axes", S, "", "axes the profile moves, comma-separated"),
        ("ok", B, "", "the run finished (false: it raised; see error)"),
        ("error", S, "", "the exception of a failed run"),
        ("duration_s", F, "s", "length of the run"),
        ("fault_free_s", F, "axis-s", "fault-free time after the warm-up, summed over axes"),
        ("inhibited_s", F, "bank-s", "time in the inhibited state after the warm-up, summed over banks"),
        ("false_alarms", I, "", "false-alarm episodes (rows of false_alarms)"),
        ("simulate_s", F, "s", "wall time of the bench twin's simulation"),
        ("evaluate_s", F, "s", "wall time of the generated C's evaluation"),
        ("metrics_s", F, "s", "wall time of the metrics")]),
    "faults": ("one row per injected fault and run (a trial)", _FAULT_KEY + [
        ("label", S, "", "the fault's label (its signal when the file gives none)"),
        ("axis", S, "", "faulted axis"),
        ("signal", S, "", "faulted signal of the bench twin"),
        ("type", S, "", "bias, drift, stuck, noise, intermittent or scale"),
        ("magnitude", F, "see unit", "size as the file wrote it: a bias's or an intermittent fault's magnitude, a "
                                 "drift's rate, a noise's sigma, a scale's factor, a stuck fault's value"),
        ("unit", S, "", "unit of magnitude as the file wrote it (a drift's per second; empty for a factor)"),
        ("magnitude_si", F, "see unit_si", "magnitude in SI units"),
        ("unit_si", S, "", "SI unit of magnitude_si"),
        ("start_s", F, "s", "onset"),
        ("stop_s", F, "s", "end (null: to the end of the run)"),
        ("bank", S, "", "bank whose decision table names the fault (null: none can)"),
        ("detect_ms", F, "ms", "detection delay after the onset (null: not within the detect window)"),
        ("isolate_ms", F, "ms", "isolation delay after the onset (null: not within the detect window)"),
        ("first_verdict", S, "", "the bank's first alarm state in the window, or missed"),
        ("wrong_isolation", B, "", "a bank of the axis isolated a fault that is not active"),
        ("wrong_names", S, "", "the wrongly isolated faults, '; '-separated"),
        ("coverage", F, "1", "fraction of the active samples in which the bank alarms"),
        ("peak_ratio", F, "1", "largest |r| / threshold of the bank's residuals while active"),
        ("detect_scale", F, "1", "largest factor on every threshold at which the fault is still detected "
                                 "within the window (ROC)")]),
    "false_alarms": ("one row per false-alarm episode", _RUN + [
        ("axis", S, "", "axis of the bank"),
        ("bank", S, "", "bank that alarmed"),
        ("start_s", F, "s", "first sample of the episode"),
        ("end_s", F, "s", "end of the episode"),
        ("residuals", S, "", "residuals that fired, comma-separated"),
        ("verdict", S, "", "the bank's state at the episode's first sample")]),
    "peaks": ("one row per run, axis and residual: fault-free margins", _RUN + [
        ("axis", S, "", "axis"),
        ("residual", S, "", "residual"),
        ("peak_ratio", F, "1", "largest fault-free |r| / threshold"),
        ("critical_ratio", F, "1", "fault-free critical level / threshold (a false alarm at 1)"),
        ("noise_rms", F, "residual unit", "largest fault-free rms change of the residual (noise statistic)"),
        ("noise_ratio", F, "1", "noise_rms / the noise test's level (null: no noise test)")]),
    "levels": ("one row per run, axis, residual and candidate persistence", _RUN + [
        ("axis", S, "", "axis"),
        ("residual", S, "", "residual"),
        ("persistence", I, "samples", "candidate persistence"),
        ("level", F, "residual unit", "smallest threshold (floor of an adaptive one) at which the counter "
                                      "never fires on the fault-free samples")]),
    "regions": ("one row per fault trial and operating-point bin (detectability map)", _FAULT_KEY + [
        ("label", S, "", "the fault's label"),
        ("beta_lo_deg", F, "deg", "bin of |beta|: lower edge"),
        ("beta_hi_deg", F, "deg", "bin of |beta|: upper edge (null: open)"),
        ("rate_lo_deg_s", F, "deg/s", "bin of |d beta/dt|: lower edge"),
        ("rate_hi_deg_s", F, "deg/s", "bin of |d beta/dt|: upper edge (null: open)"),
        ("current_lo_a", F, "A", "bin of the motor current |i|: lower edge"),
        ("current_hi_a", F, "A", "bin of the motor current |i|: upper edge (null: open)"),
        ("seconds", F, "s", "active time in the bin, from detect_window_s after the onset"),
        ("alarm_s", F, "s", "of which the fault's bank alarms"),
        ("isolated_s", F, "s", "of which the bank isolates this fault")]),
    "roc_false_alarms": ("one row per run, bank and threshold scale", _RUN + [
        ("axis", S, "", "axis of the bank"),
        ("bank", S, "", "bank"),
        ("scale", F, "1", "factor on every threshold of the bank"),
        ("stretches", I, "", "fault-free stretches in which the bank alarms at that scale")]),
    "roc_detection": ("one row per fault trial and threshold scale", _FAULT_KEY + [
        ("label", S, "", "the fault's label"),
        ("scale", F, "1", "factor on every threshold of the fault's bank"),
        ("detect_ms", F, "ms", "detection delay at that scale (null: not within the detect window)")]),
}


def schema(name, meta=None):
    """The pyarrow schema of table ``name``, units and descriptions in the field metadata."""
    what, cols = TABLES[name]
    fields = [pa.field(c, t, metadata={"unit": u, "description": d}) for c, t, u, d in cols]
    return pa.schema(fields, metadata={"table": name, "description": what, **(meta or {})})


def _edge(edges, j):
    return (edges[j], edges[j + 1] if j + 1 < len(edges) else None)


def table_rows(campaign, rows):
    """``{table name: [row dicts]}`` of stored campaign rows (cases in the campaign's order)."""
    cases = {c.name: c for c in campaign.cases}
    order = {c.name: i for i, c in enumerate(campaign.cases)}
    edges = [getattr(campaign.edges, field) for _, field, _ in AXES]
    out = {name: [] for name in TABLES}
    for r in sorted((r for r in rows if r["case"] in cases), key=lambda r: (order[r["case"]], r["seed"])):
        c = cases[r["case"]]
        key = {"case": r["case"], "seed": r["seed"]}
        out["runs"].append(dict(key, base=c.base or c.name, experiment=c.experiment, axes=",".join(c.axes),
                                ok=r["ok"], error=r["error"], duration_s=r["duration_s"],
                                fault_free_s=r["fault_free_s"], inhibited_s=r["inhibited_s"],
                                false_alarms=len(r["false_alarms"]), **r["timing"]))
        for e in r["false_alarms"]:
            out["false_alarms"].append(dict(key, **{k: e[k] for k in ("axis", "bank", "start_s", "end_s", "verdict")},
                                            residuals=",".join(e["residuals"])))
        for p in r["peaks"]:
            out["peaks"].append(dict(key, **p))
        for lv in r["levels"]:
            out["levels"].append(dict(key, **lv))
        for b in r.get("roc_false_alarms") or ():
            out["roc_false_alarms"] += [dict(key, axis=b["axis"], bank=b["bank"], scale=s, stretches=k)
                                        for s, k in zip(ROC_SCALES, b["episodes"])]
        for i, f in enumerate(r["faults"]):
            fkey = dict(key, fault=i)
            out["faults"].append(dict(fkey, **{c_: f.get(c_) for c_, *_ in TABLES["faults"][1]
                                               if c_ not in fkey and c_ != "wrong_names"},
                                      wrong_names="; ".join(f["wrong_names"])))
            for reg in f.get("regions") or ():
                (b0, b1), (r0, r1), (c0, c1) = (_edge(e, reg[k]) for e, k in
                                                zip(edges, ("beta_bin", "rate_bin", "current_bin")))
                out["regions"].append(dict(fkey, label=f["label"], beta_lo_deg=b0, beta_hi_deg=b1,
                                           rate_lo_deg_s=r0, rate_hi_deg_s=r1, current_lo_a=c0, current_hi_a=c1,
                                           seconds=reg["seconds"], alarm_s=reg["alarm_s"],
                                           isolated_s=reg["isolated_s"]))
            if f.get("roc_detect_ms") is not None:
                out["roc_detection"] += [dict(fkey, label=f["label"], scale=s, detect_ms=d)
                                         for s, d in zip(ROC_SCALES, f["roc_detect_ms"])]
    return out


def write_tables(out, campaign, rows, manifest):
    """Write ``out/tables/NAME.parquet`` for every table (each atomically); returns their paths."""
    folder = out / "tables"
    folder.mkdir(exist_ok=True)
    meta = {k: str(manifest.get(k, "")) for k in ("campaign", "spec_digest", "config_digest", "firmware_digest",
                                                  "metrics_digest", "arith")}
    meta["roc_scales"] = json.dumps(list(ROC_SCALES))
    paths = []
    for name, data in table_rows(campaign, rows).items():
        sch = schema(name, meta)
        clean = [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()} for d in data]
        table = pa.Table.from_pylist(clean, schema=sch)
        sink = pa.BufferOutputStream()
        pq.write_table(table, sink)
        path = folder / f"{name}.parquet"
        write_atomic(path, sink.getvalue().to_pybytes())
        paths.append(path)
    return paths
