"""The campaign report (tvcfdi/campaign/report.py): a self-contained page.

One small campaign (2 seeds, 6 s runs, in-process) is run once for the
module; its report is checked for content, self-containment, escaping of
user labels and byte-stable output. Selection and verdict classes are
checked on hand-made rows.
"""
import base64
import io
import re

import pytest

from tvcfdi.campaign import load_campaign, run_campaign
from tvcfdi.campaign.report import _verdict_kind, render_report, worst_runs, write_report
from tvcfdi.campaign.runner import design_firmware_for
from tvcfdi.campaign.metrics import bank_views
from tvcfdi.campaign.store import ResultStore
from tvcfdi.campaign.summary import summarize

WEIRD = '<b>&"$x$"</b>'
IMG = '<img src="data:image/png;base64,'
SPEC = {
    "campaign": {"name": "report_smoke", "seeds": [7, 8]},
    "case": [
        {"name": "nominal", "experiment": "sine", "axes": ["pitch", "yaw"], "duration_s": 6.0},
        {"name": "beta_sw", "experiment": "sine", "duration_s": 6.0,
         "fault": [{"axis": "pitch", "signal": "beta", "type": "bias", "magnitudes": [0.5, 2.0], "unit": "deg",
                    "start_s": 3.0}]},
        {"name": "weird", "experiment": "sine", "duration_s": 6.0,
         "fault": [{"axis": "pitch", "signal": "y_a", "type": "bias", "magnitude": 6.0, "unit": "mm",
                    "start_s": 3.0, "label": WEIRD}]},
    ],
}


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    """The campaign run once in-process with the default firmware built once."""
    from tvcfdi.fly_safe_firmware import generate_fly_safe as generate
    firmware = tmp_path_factory.mktemp("fw") / "fly_safe"
    generate(out=firmware, cases=[("short sine", "sine", None)], log=lambda m: None)
    out = tmp_path_factory.mktemp("campaign")
    campaign = load_campaign(SPEC)
    summary = run_campaign(campaign, out, workers=0, progress=False, firmware_dir=firmware, log=lambda m: None)
    fw = design_firmware_for(None, campaign.arith, firmware)
    return out, campaign, summary, ResultStore.read(out), fw


def _strip_images(page):
    return re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]*", "data:image/png;base64,", page)


def test_report_is_self_contained_and_complete(done):
    out, campaign, summary, rows, fw = done
    page = (out / "report.html").read_text()
    for name in ("nominal", "beta_sw@0.5", "beta_sw@2", "weird", "report_smoke", summary["firmware_digest"]):
        assert name in page
    # delay histograms + detection against size + 4 worst runs (8 runs, all ok)
    assert page.count(IMG) == 6
    from PIL import Image
    for data in re.findall(r"data:image/png;base64,([A-Za-z0-9+/=]+)", page):
        img = Image.open(io.BytesIO(base64.b64decode(data)))
        assert img.format == "PNG" and img.size[0] > 300
    text = _strip_images(page)
    assert "http" not in text and "<script" not in text and "url(" not in text
    assert re.findall(r'src="(?!data:image/png;base64,)', text) == []
    assert "Detection against fault size" in page and "Worst runs" in page
    assert page.count("<h3>") == 4


def test_labels_from_user_files_are_escaped(done):
    out, *_ = done
    page = (out / "report.html").read_text()
    assert WEIRD not in page
    assert "&lt;b&gt;&amp;&quot;$x$&quot;&lt;/b&gt;" in page


def test_report_is_byte_stable(done, tmp_path):
    out, campaign, summary, rows, fw = done
    first = (out / "report.html").read_bytes()
    (tmp_path / "again").mkdir()
    write_report(tmp_path / "again", campaign, summary, list(reversed(rows)), fw, None)
    assert (tmp_path / "again" / "report.html").read_bytes() == first


def test_no_sweep_no_probability_figure(done):
    out, campaign, summary, rows, fw = done
    spec = {"campaign": SPEC["campaign"], "case": [SPEC["case"][0], SPEC["case"][2]]}
    sub = load_campaign(spec)
    keep = [r for r in rows if r["case"] in ("nominal", "weird")]
    page = render_report(sub, summarize(sub, keep, fw.digest), keep, fw, None)
    assert "Detection against fault size" not in page
    assert page.count(IMG) == 1 + 4
    assert "beta_sw" not in page


def test_failed_runs_listed_escaped(done):
    out, campaign, summary, rows, fw = done
    bad = dict(rows[0], seed=99, ok=False, error="ValueError: <bad> & worse (x.py:1)", false_alarms=[],
               faults=[], peaks=[])
    page = render_report(campaign, summarize(campaign, rows + [bad], fw.digest), rows + [bad], fw, None)
    assert "Failed runs" in page and "ValueError: &lt;bad&gt; &amp; worse" in page


def _row(case, seed, fa=0, faults=(), crit=0.5):
    return {"case": case, "seed": seed, "ok": True, "error": None,
            "false_alarms": [{"axis": "pitch", "bank": "mechanical", "start_s": 1.0, "end_s": 1.1,
                              "residuals": ["r3_MA"], "verdict": "detected"}] * fa,
            "faults": list(faults), "peaks": [{"axis": "pitch", "residual": "r3_MA", "peak_ratio": crit,
                                               "critical_ratio": crit}]}


def _fault(label="beta", detect=50.0, wrong=(), signal="beta", start=3.0, stop=None, verdict=None):
    return {"label": label, "axis": "pitch", "signal": signal, "type": "bias", "start_s": start, "stop_s": stop,
            "detect_ms": detect, "isolate_ms": detect, "wrong_isolation": bool(wrong), "wrong_names": list(wrong),
            "peak_ratio": 2.0, "coverage": 1.0,
            "first_verdict": verdict or ("missed" if detect is None else "isolated: beta (f2_MA)")}


def test_worst_runs_take_each_kind_in_turn():
    campaign = load_campaign(SPEC)
    rows = [_row("nominal", 7, crit=0.9), _row("nominal", 8, fa=1), _row("nominal", 9, fa=3),
            _row("beta_sw@2", 7, faults=[_fault(detect=None)]),
            _row("beta_sw@2", 8, faults=[_fault()]),
            _row("weird", 7, faults=[_fault(wrong=["mechanical: theta"])]), _row("weird", 8, crit=0.95)]
    picked = worst_runs(campaign, rows, n=4)
    assert [(r["case"], r["seed"]) for r, _ in picked] == [("nominal", 9), ("weird", 7), ("beta_sw@2", 7),
                                                          ("weird", 8)]
    assert "3 false alarm" in picked[0][1] and "wrong isolation" in picked[1][1] and "missed" in picked[2][1]
    assert "0.95" in picked[3][1]
    more = worst_runs(campaign, rows, n=10)
    assert len(more) == len({(r["case"], r["seed"]) for r, _ in more}) == len(rows)
    assert worst_runs(campaign, [dict(rows[0], ok=False)], n=4) == []


def test_verdict_kinds(done):
    *_, fw = done
    banks = bank_views(fw.design)
    f1 = _fault("f1_PS", signal="power_unit", start=2.0, verdict="isolated: f1_PS")
    f2 = _fault("f2_PS", signal="i_meas_1", start=4.0, detect=0.0, verdict="isolated: f1_PS")
    assert _verdict_kind(banks, f1, [f1, f2]) == "correct"
    assert _verdict_kind(banks, f2, [f1, f2]) == "other"          # f1_PS is active then
    assert _verdict_kind(banks, f2, [f2]) == "wrong"
    assert _verdict_kind(banks, dict(f2, first_verdict="detected"), [f2]) == "partial"
    assert _verdict_kind(banks, dict(f2, first_verdict="isolated: f1_PS (or several)"), [f2]) == "partial"
    assert _verdict_kind(banks, _fault(detect=None), []) == "missed"
    ended = dict(f1, stop_s=3.0)
    assert _verdict_kind(banks, f2, [ended, f2]) == "wrong"      # f1_PS stopped before f2_PS began


def test_wilson_interval_and_envelope_keep_the_extremes():
    import numpy as np
    from tvcfdi.campaign.report import _envelope, _wilson
    z2 = 1.959964 ** 2
    lo, hi = _wilson(0, 4)
    assert lo == 0.0 and hi == pytest.approx(z2 / (4 + z2))      # no success in 4: upper bound z^2/(n+z^2)
    lo, hi = _wilson(10, 10)
    assert hi == pytest.approx(1.0) and lo == pytest.approx(10 / (10 + z2))
    assert _wilson(0, 0) == (0.0, 1.0)
    t = np.arange(10_001) * 1e-3
    a = np.zeros((t.size, 2))
    a[4321, 0], a[10_000, 1] = 7.0, 3.0                          # one-sample peaks, one in the ragged tail
    td, ad = _envelope(t, a, points=100)
    assert ad.shape == (td.size, 2) and td.size <= 102
    assert ad[:, 0].max() == 7.0 and ad[:, 1].max() == 3.0
    assert td[np.argmax(ad[:, 0])] <= t[4321] < td[np.argmax(ad[:, 0]) + 1]
