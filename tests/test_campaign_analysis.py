"""Campaign results for analysis (issue 25 item 5, issue 26 items 2 and 4):

* the counters' closed forms against the firmware's counter written as a loop;
* the trade-off curve (ROC) stored per run against the firmware's decision
  logic (the Python reference) run again with every threshold scaled;
* the detectability map's counts and its smallest-magnitude rule;
* the flat result tables: their columns, units and descriptions equal the
  docs' list, fault rows carry magnitude and unit, the docs' pandas example runs;
* summary.json's ``detectability`` and ``roc`` come from the stored rows alone.
"""
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings, strategies as st

from tvcfdi.campaign import load_campaign, metrics, run_campaign
from tvcfdi.campaign.counters import alarm_segments, critical_level, first_fire
from tvcfdi.campaign.detectability import Edges, region_counts
from tvcfdi.campaign.store import ResultStore
from tvcfdi.campaign.summary import summarize
from tvcfdi.campaign.tables import TABLES

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "campaign-format.md"


@dataclass(frozen=True)
class Fast:
    ratio: float
    step: int


# --- the counters ---------------------------------------------------------------------------

def counter(a, strong, reset, N, fast, lam):
    """The firmware's up/down counter at threshold lam, as a loop: fired flags."""
    c, f, out = 0, False, []
    for x, s, r in zip(a, strong, reset):
        if r:
            c, f = 0, False
        elif x > lam:
            up = fast.step if fast is not None and s > fast.ratio * lam else 1
            c = min(c + up, N)
            f = f or c == N
        else:
            c = max(c - 1, 0)
            f = f and c > 0
        out.append(f)
    return np.array(out)


def stretches(a, reset, Ns, fired, lam):
    """Alarm stretches by their definition: a boundary at a reset or after
    max(N) samples with every residual at or under lam; a stretch counts
    when the bank (any residual) fires in it."""
    count, seen, calm = 0, False, 0
    for k in range(a.shape[0]):
        if reset[k]:
            seen, calm = False, 0
            continue
        calm = calm + 1 if (a[k] <= lam).all() else 0
        if calm >= max(Ns):
            seen = False
            if calm == max(Ns):
                continue
        if fired[k] and not seen:
            count, seen = count + 1, True
    return count


streams = st.tuples(st.integers(1, 150), st.integers(1, 3), st.integers(0, 2**31), st.booleans(), st.booleans())


def make(spec):
    n, m, seed, with_fast, with_noise = spec
    rng = np.random.default_rng(seed)
    strong = np.round(rng.gamma(1.5, 0.5, (n, m)), 2)
    a = np.where(rng.random((n, m)) < (0.05 if with_noise else 0.0), np.inf, strong)
    reset = rng.random(n) < 0.05
    Ns = [int(x) for x in rng.integers(1, 8, m)]
    fast = [Fast(2.0, int(rng.integers(2, 5))) if with_fast and rng.random() < 0.5 else None for _ in range(m)]
    return a, strong, reset, Ns, fast


SCALES = (0.5, 0.8, 1.0, 1.2, 1.5, 2.0)


@settings(max_examples=80, deadline=None)
@given(streams)
def test_first_fire_and_alarm_stretches_are_the_counters(spec):
    a, strong, reset, Ns, fast = make(spec)
    k = first_fire(a, strong, reset, Ns, fast, SCALES)
    segs = alarm_segments(a, strong, reset, Ns, fast, SCALES)
    for g, lam in enumerate(SCALES):
        fired = np.zeros(a.shape[0], bool)
        for i in range(a.shape[1]):
            fired |= counter(a[:, i], strong[:, i], reset, Ns[i], fast[i], lam)
        assert k[g] == (int(np.argmax(fired)) if fired.any() else -1)
        assert segs[g] == stretches(a, reset, Ns, fired, lam)
        episodes = int(np.count_nonzero(np.diff(np.concatenate([[0], fired.astype(int)])) == 1))
        assert segs[g] <= episodes and (segs[g] == 0) == (episodes == 0)


@settings(max_examples=80, deadline=None)
@given(streams)
def test_critical_level_with_a_separate_fast_ratio(spec):
    a, strong, reset, Ns, fast = make(spec)
    L = critical_level(a[:, 0], reset, Ns[0], fast[0], strong[:, 0])
    assert not counter(a[:, 0], strong[:, 0], reset, Ns[0], fast[0], L).any()
    if 0 < L < np.inf:
        assert counter(a[:, 0], strong[:, 0], reset, Ns[0], fast[0], np.nextafter(L, -1.0)).any()


# --- the map ------------------------------------------------------------------------------------

def test_region_counts_bin_the_operating_point():
    edges = Edges(beta_deg=(0.0, 2.0, 8.0), rate_deg_s=(0.0, 10.0), current_a=(0.0, 1.0))
    op = np.array([[1.0, 0.0, 0.5], [1.5, 20.0, 0.5], [9.0, 0.0, 3.0], [9.0, 0.0, 3.0], [2.0, 10.0, 1.0]])
    got = region_counts(edges, op, np.array([1, 0, 1, 1, 0], bool), np.array([1, 0, 0, 1, 0], bool), dt=0.5)
    got = {(r["beta_bin"], r["rate_bin"], r["current_bin"]): (r["seconds"], r["alarm_s"], r["isolated_s"])
           for r in got}
    assert got == {(0, 0, 0): (0.5, 0.5, 0.5), (0, 1, 0): (0.5, 0.0, 0.0), (2, 0, 1): (1.0, 1.0, 0.5),
                   (1, 1, 1): (0.5, 0.0, 0.0)}


def _trial(magnitude, beta_bin, seconds, isolated):
    return {"label": "beta", "axis": "pitch", "signal": "beta", "bank": "mechanical", "magnitude": magnitude,
            "unit": "deg", "regions": [{"beta_bin": beta_bin, "rate_bin": 0, "current_bin": 0, "seconds": seconds,
                                        "alarm_s": seconds, "isolated_s": isolated}], "roc_detect_ms": None}


def test_smallest_magnitude_per_region_follows_the_sweep():
    from tvcfdi.campaign.detectability import detectability
    campaign = load_campaign({"campaign": {"name": "m", "seeds": [1]},
                              "case": [{"name": "b", "duration_s": 3.0, "fault": [
                                  {"axis": "pitch", "signal": "beta", "type": "bias", "magnitudes": [0.5, 1.0, 2.0],
                                   "unit": "deg", "start_s": 1.0}]}]})
    # bin 0: 0.5 fails, 1 and 2 pass -> 1; bin 1: 2 fails -> blind; bin 2: only 0.1 s -> no data
    trials = {0.5: [(0, 1.0, 0.5), (1, 1.0, 1.0)], 1.0: [(0, 1.0, 0.95), (1, 1.0, 1.0), (2, 0.1, 0.1)],
              2.0: [(0, 2.0, 2.0), (1, 1.0, 0.2)]}
    rows = [{"case": f"b@{m:g}", "seed": 1, "ok": True, "faults": [_trial(m, *t) for t in ts]}
            for m, ts in trials.items()]
    mp = detectability(campaign, rows, 0.9)["beta"]["maps"]["beta_rate"]
    smallest = [mp["smallest_isolated"][i][0] for i in range(3)]
    assert smallest == [1.0, None, None]
    assert mp["isolated"][1][0][0] == 0.95 and mp["isolated"][1][2][0] is None       # 0.1 s < MIN_SECONDS
    assert mp["seconds"][2][0][0] == 2.0 and mp["smallest_detected"][1][0] == 0.5


# --- one campaign end to end --------------------------------------------------------------------

SPEC = {
    "campaign": {"name": "analysis", "seeds": [21, 22], "detect_window_s": 1.0},
    "case": [
        {"name": "free", "experiment": "step", "axes": ["pitch", "yaw"], "duration_s": 6.0,
         "profile": {"amplitudes_deg": [8.5, 9.0]}},
        {"name": "beta", "experiment": "step", "axes": ["pitch", "yaw"], "duration_s": 6.0,
         "profile": {"amplitudes_deg": [2.0, 8.0]},
         "fault": [{"axis": "pitch", "signal": "beta", "type": "bias", "magnitudes": [0.5, 2.0], "unit": "deg",
                    "start_s": 2.5}]},
        {"name": "ps", "experiment": "sine", "axes": ["pitch", "yaw"], "duration_s": 6.0,
         "fault": [{"axis": "yaw", "signal": "i_meas_1", "type": "bias", "magnitude": 1000.0, "unit": "mA",
                    "start_s": 2.5}]},
    ],
}


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    from tvcfdi.fly_safe_firmware import generate_fly_safe as generate
    firmware = tmp_path_factory.mktemp("fw") / "fly_safe"
    generate(out=firmware, cases=[("short sine", "sine", None)], log=lambda m: None)
    out = tmp_path_factory.mktemp("campaign") / "analysis"
    campaign = load_campaign(SPEC)
    summary = run_campaign(campaign, out, workers=0, progress=False, firmware_dir=firmware, log=lambda m: None)
    return out, campaign, summary, firmware


def doc_tables():
    """``{table: [(column, type, unit, description)]}`` as docs/campaign-format.md lists them."""
    text = DOC.read_text().split("## Result tables", 1)[1].split("\n## ", 1)[0]
    out = {}
    for name, body in re.findall(r"^### `(\w+)`\n(.*?)(?=^### |\Z)", text, flags=re.M | re.S):
        rows = [[c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", ln.strip()[1:-1])]
                for ln in body.splitlines() if ln.startswith("| ") and not ln.startswith("| column")]
        out[name] = [tuple(r) for r in rows]
    return out


def test_the_tables_written_are_the_documented_ones(done):
    out = done[0]
    documented = doc_tables()
    assert sorted(documented) == sorted(TABLES) == sorted(p.stem for p in (out / "tables").glob("*.parquet"))
    for name, cols in documented.items():
        schema = pq.read_schema(out / "tables" / f"{name}.parquet")
        written = [(f.name, str(f.type), f.metadata[b"unit"].decode(), f.metadata[b"description"].decode())
                   for f in schema]
        assert written == cols, name
        meta = schema.metadata
        assert meta[b"table"] == name.encode() and meta[b"campaign"] == b"analysis"
        assert json.loads(meta[b"roc_scales"]) == list(metrics.ROC_SCALES)
        assert name == "false_alarms" or pq.read_table(out / "tables" / f"{name}.parquet").num_rows > 0, name


def test_fault_rows_carry_their_magnitude_and_unit(done):
    out = done[0]
    faults = pq.read_table(out / "tables" / "faults.parquet").to_pylist()
    by_case = {(f["case"], f["seed"]): f for f in faults}
    assert set(by_case) == {(c, s) for c in ("beta@0.5", "beta@2", "ps") for s in (21, 22)}
    b = by_case[("beta@2", 21)]
    assert (b["magnitude"], b["unit"], b["unit_si"]) == (2.0, "deg", "rad")
    assert b["magnitude_si"] == pytest.approx(np.radians(2.0))
    p = by_case[("ps", 22)]
    assert (p["magnitude"], p["unit"], p["magnitude_si"], p["unit_si"]) == (1000.0, "mA", 1.0, "A")
    runs = pq.read_table(out / "tables" / "runs.parquet").to_pylist()
    assert {(r["case"], r["base"]) for r in runs} >= {("beta@0.5", "beta"), ("free", "free")}


def test_the_docs_pandas_example_runs(done, capsys):
    text = DOC.read_text().split("## Result tables", 1)[1]
    code = re.search(r"```python\n(.*?)```", text, flags=re.S).group(1)
    exec(compile(code.replace("out/sensitivity", str(done[0])), "docs/campaign-format.md", "exec"), {})
    printed = capsys.readouterr().out
    assert "b'ms'" in printed and "detection delay" in printed and "beta" in printed


def test_map_and_roc_come_from_the_stored_rows_alone(done, monkeypatch):
    import tvcfdi.campaign.execution as execution
    out, campaign, summary, _ = done

    def nothing(*args, **kwargs):
        raise AssertionError("nothing is simulated or evaluated again")

    monkeypatch.setattr(execution, "simulate", nothing)
    monkeypatch.setattr(execution, "evaluator", nothing)
    again = summarize(campaign, ResultStore.read(out), summary["firmware_digest"])
    assert again["detectability"] == summary["detectability"] and again["roc"] == summary["roc"]
    assert json.loads((out / "summary.json").read_text())["roc"] == summary["roc"]
    det = summary["detectability"]
    assert set(det) == {"beta", "i_meas_1"}
    assert set(det["i_meas_1"]["maps"]) == {"beta_rate", "beta_current"} and set(det["beta"]["maps"]) == {"beta_rate"}
    mp = det["beta"]["maps"]["beta_rate"]
    total = np.asarray(mp["seconds"]).sum(axis=(1, 2))       # per magnitude: active time after the window
    assert np.allclose(total, 2 * (6.0 - 2.5 - 1.0), atol=0.01)
    roc = summary["roc"]
    one = roc["scales"].index(1.0)
    for key, case in (("beta", "beta@"), ("i_meas_1", "ps")):
        f = roc["faults"][key]
        firmware = [summary["cases"][c]["faults"][key]["detected"] for c in summary["cases"] if c.startswith(case)]
        assert [d[one] for d in f["detected"]] == firmware
        assert all(np.all(np.diff(d) <= 0) for d in f["detected"])          # higher thresholds: fewer detected
    assert roc["false_alarm_stretches"][one] <= roc["false_alarms_at_1"]


def _scaled_reference(fw, x, lam):
    """Status words of the firmware's decision logic (the Python reference) with every threshold x lam."""
    from sim_harness.verify import reference as ref
    d = fw.design
    valid, held = ref._validated(d, np.asarray(x, np.float32), np.float32)
    sig = ref._signals(d, held, np.float32)
    r32, window = ref.trim_residuals(d, ref._residuals(d, sig, np.float32), valid, ref.trim_limits(d, np.float32))
    traces = [np.float32(lam) * np.asarray(t, np.float32)
              for t in ref.threshold_traces(d, np.column_stack([sig[k] for k in d.signals]))]
    return ref.status_words(d, r32, valid, traces, ref.noise_levels(d), window), traces


@pytest.mark.parametrize("case, seed, scales", [("beta@0.5", 21, metrics.ROC_SCALES),
                                                ("free", 22, (0.3, 0.4, 0.5, 0.6, 0.8))])
def test_stored_roc_is_the_firmware_logic_with_scaled_thresholds(done, monkeypatch, case, seed, scales):
    """What a run stores per scale, against the reference decision logic run
    again at that scale: the same detection delays, and false-alarm stretches
    never more than the firmware's episodes (zero exactly when it has none)."""
    from tvcfdi.campaign.detectability import operating_point
    from tvcfdi.campaign.execution import design_firmware_for, evaluator, simulate_run
    from sim_harness.verify.reference import firmware_inputs
    out, campaign, summary, firmware = done
    monkeypatch.setattr(metrics, "ROC_SCALES", scales)
    fw = design_firmware_for(None, "float32", firmware)
    c = next(k for k in campaign.cases if k.name == case)
    log = simulate_run(c, seed, None)
    x = firmware_inputs(fw.design, log)
    res, status, thr = evaluator(fw)(x)
    banks = metrics.bank_views(fw.design)
    args = (fw.design.sample_time, fw.design.settings.settle_samples, 1.0, 1.0, None)
    stored = metrics.evaluate_run(banks, res, status, c.scenario.faults, *args, thr,
                                  operating_point(log, ["pitch", "yaw"]), campaign.edges)
    tol = max(max(b.persistence) for b in banks) * fw.design.sample_time * 1000.0
    episodes_seen = 0
    for g, lam in enumerate(scales):
        words, traces = _scaled_reference(fw, x, lam)
        again = metrics.evaluate_run(banks, res, words, c.scenario.faults, *args, [np.asarray(t, float) for t in traces])
        for f, s in zip(again["faults"], stored["faults"]):
            if f["detect_ms"] is None or s["roc_detect_ms"][g] is None:
                assert f["detect_ms"] == s["roc_detect_ms"][g] or max(f["detect_ms"] or 0, s["roc_detect_ms"][g] or 0) \
                    > 1000.0 - tol
            else:
                assert abs(f["detect_ms"] - s["roc_detect_ms"][g]) <= tol
            assert (s["detect_scale"] > lam) == (s["roc_detect_ms"][g] is not None)
        for b in stored["roc_false_alarms"]:
            n = sum(1 for e in again["false_alarms"] if (e["axis"], e["bank"]) == (b["axis"], b["bank"]))
            assert b["episodes"][g] <= n and (b["episodes"][g] == 0) == (n == 0), (lam, b, n)
            episodes_seen += n
    assert episodes_seen > 0 or case != "free"       # the fault-free case does reach false alarms at 0.3
