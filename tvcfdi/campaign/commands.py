"""``tvcfdi campaign`` and ``tvcfdi thresholds``.

    tvcfdi campaign SPEC.toml --out DIR [--scheduler ADDRESS] [--workers N] [--config FILE] [--arith q31]
    tvcfdi thresholds SPEC.toml --out FILE.toml [--runs DIR] [--config FILE] [--workers N] [--scheduler ADDRESS]

campaign: every case of SPEC once per seed, simulated by the bench twin and
evaluated by the generated C of --config, on Dask; results in DIR (resumable:
rerun the same command), DIR/summary.json and DIR/report.html.
thresholds: runs SPEC (stored in --runs, default FILE.runs/) and writes a
configuration whose [fdi.residuals.*] come from its fault-free time by the
firmware's up/down-counter rule (docs/campaign-format.md).
Bad input exits 2 naming the file, the case and the key.
"""
from __future__ import annotations

CAMPAIGN_DOC = """Run every case of SPEC once per seed: the bench twin simulates, the
generated C of --config evaluates, on Dask. Results go to DIR (resumable:
rerun the same command), DIR/summary.json and DIR/report.html
(docs/campaign-format.md). Bad input exits 2 naming the file, the case and the key."""

THRESHOLDS_DOC = """Design thresholds and persistence from a campaign's fault-free time: run
SPEC (runs stored in --runs, default FILE.runs/) and write a configuration
whose [fdi.residuals.*] follow the firmware's up/down-counter rule
(docs/campaign-format.md). An existing FILE is replaced only if this command
wrote it. Bad input exits 2 naming the file, the case and the key."""

import dataclasses
import sys
from pathlib import Path

from codegen.config.fdi import AdaptiveThreshold, SharedAdaptive
from sim_harness.verify.device import DeviceError
from tvcfdi.bench import load_bench
from tvcfdi.console import input_error

from tvcfdi.campaign import compare as compare_module
from tvcfdi.campaign.compare import CompareError, compare, differences, load_summary
from tvcfdi.campaign.runner import run_campaign
from tvcfdi.campaign.spec import ARITHS, CampaignError, load_campaign
from tvcfdi.campaign.store import ResultStore, StoreError
from tvcfdi.campaign.thresholds import (PROVENANCE, ThresholdError, design_thresholds, short_training,
                                       training_seeds, write_config)


def _common(p):
    p.add_argument("spec", help="campaign TOML (docs/campaign-format.md; examples in campaigns/)")
    p.add_argument("--config", help="bench configuration TOML whose firmware is evaluated "
                                    "(default: configs/fly_safe.toml)")
    p.add_argument("--workers", type=int, default=2, help="local Dask workers (default 2; 0: in this process)")
    p.add_argument("--scheduler", help="address of a running Dask scheduler, e.g. tcp://127.0.0.1:8786")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--firmware", help="evaluate with this existing generate-firmware output of --config "
                                      "(its library's digest is checked) instead of generating one")


def add_campaign_arguments(p):
    _common(p)
    p.add_argument("--out", required=True, help="results directory (new, empty, or this campaign's to resume)")
    p.add_argument("--arith", choices=ARITHS, help="arithmetic of the generated C the runs evaluate "
                                                   "(default: the spec's [campaign] arith, else float32)")


def add_threshold_arguments(p):
    _common(p)
    p.add_argument("--out", required=True, help="configuration TOML to write")
    p.add_argument("--runs", help="directory of the training runs (default: OUT.runs/)")


def _load(args):
    """``(campaign, bench)``: the spec checked against the bench, the bench read once."""
    if args.workers < 0:
        raise CampaignError("<command line>", "--workers", f"must be >= 0, got {args.workers}")
    bench = load_bench(args.config)
    campaign = load_campaign(args.spec, bench)
    arith = getattr(args, "arith", None)
    return (dataclasses.replace(campaign, arith=arith) if arith else campaign), bench


def _fail(command, exc):
    return input_error(f"tvcfdi {command}", exc)


def format_summary(summary):
    lines = [f"campaign {summary['campaign']}: firmware {summary['firmware_digest'][:16]} ({summary['arith']}), "
             f"{summary['totals']['runs']} runs, {summary['totals']['failed']} failed"]
    for name, c in summary["cases"].items():
        far = "-" if c["far_per_h"] is None else f"{c['far_per_h']:.3g}/h (95 % <= {c['far_upper_95_per_h']:.3g})"
        lines.append(f"  {name}: {c['runs']} runs, fault-free {c['fault_free_s']:.0f} s, "
                     f"false alarms {c['false_alarms']} ({far}), inhibited {c['inhibited_s']:.1f} s")
        for label, f in c["faults"].items():
            d = f["detect_delay_ms"]["median"]
            lines.append(f"    {label}: detected {f['detected']}/{f['trials']}, isolated {f['isolated']}, "
                         f"wrong {f['wrong_isolations']}, median delay "
                         f"{'-' if d is None else f'{d:.0f} ms'}, coverage {100 * f['coverage']:.0f} %")
    for key, what in (("worst_critical_ratio", "critical ratio"), ("worst_noise_ratio", "noise ratio")):
        w = summary["totals"].get(key)
        if w is not None:
            lines.append(f"  largest fault-free {what} {w['ratio']:.3f} ({w['axis']} {w['residual']}, {w['case']}; "
                         "a false alarm at 1)")
    for key, what in (("min_detectable", "detected"), ("min_isolated", "isolated")):
        if summary.get(key):
            lines.append(f"  smallest {what} in >= 90 %: " + ", ".join(
                f"{k} {'-' if v is None else f'{v:g}'}" for k, v in summary[key].items()))
    roc = summary.get("roc")
    if roc and 1.0 in roc["scales"] and 1.2 in roc["scales"]:
        a, b = roc["scales"].index(1.0), roc["scales"].index(1.2)
        trials = sum(sum(f["trials"]) for f in roc["faults"].values())
        det = [sum(sum(d[j] for d in f["detected"]) for f in roc["faults"].values()) for j in (a, b)]
        fa = roc["false_alarm_stretches"]
        lines.append(f"  every threshold x1.2 (from the stored runs): false-alarm stretches {fa[a]} -> {fa[b]}, "
                     f"detected {det[0]} -> {det[1]} of {trials} trials")
    return "\n".join(lines)


def cmd_campaign(args):
    """``tvcfdi campaign``."""
    try:
        campaign, bench = _load(args)
        trained = training_seeds(args.config) & set(campaign.seeds)
        if trained:
            raise CampaignError(args.spec, "campaign.seeds",
                                f"seeds {sorted(trained)[:5]} were used to design the thresholds of "
                                f"{args.config or 'the configuration'}; evaluate on other seeds")
        summary = run_campaign(campaign, args.out, bench, args.scheduler, args.workers,
                               progress=not args.no_progress, log=lambda m: print(m, file=sys.stderr),
                               firmware_dir=args.firmware)
    except KeyboardInterrupt:
        print("tvcfdi campaign: interrupted; finished runs are stored, rerun the same command to resume",
              file=sys.stderr)
        return 130
    except (CampaignError, StoreError, DeviceError, ValueError, OSError) as exc:
        return _fail("campaign", exc)
    print(format_summary(summary))
    print(f"  wrote {Path(args.out) / 'summary.json'}, report.html and tables/")
    if summary["totals"]["runs"] and summary["totals"]["failed"] == summary["totals"]["runs"]:
        first = next((r["error"] for r in ResultStore.read(args.out) if not r["ok"]), "")
        print(f"tvcfdi campaign: error: every run failed (the first: {first})", file=sys.stderr)
        return 1
    return 0


COMPARE_DOC = (compare_module.__doc__ or "").strip()


def add_compare_arguments(p):
    p.add_argument("before", help="campaign directory (or its summary.json)")
    p.add_argument("after", help="campaign directory (or its summary.json) of the same campaign")
    p.add_argument("--different-campaigns", action="store_true",
                   help="compare summaries of two different campaigns anyway (with a warning)")


def run_compare(args):
    """``tvcfdi compare``."""
    try:
        before, after = load_summary(args.before), load_summary(args.after)
        diff = differences(before, after)
        if diff and before["campaign"] != after["campaign"] and not args.different_campaigns:
            raise CompareError(f"{args.before} and {args.after} hold different campaigns ({diff[0]}); "
                               "compare runs of one campaign, or give --different-campaigns")
        for d in diff:
            print(f"tvcfdi compare: warning: {args.before} and {args.after}: {d}", file=sys.stderr)
        print(compare(before, after))
    except (OSError, ValueError) as exc:
        return _fail("compare", exc)
    return 0


def run_thresholds(args):
    """``tvcfdi thresholds``."""
    out = Path(args.out)
    try:
        campaign, bench = _load(args)
        if out.exists() and (not out.is_file() or not out.read_text(errors="replace").startswith(PROVENANCE)):
            raise StoreError(f"--out {out}: exists and was not written by tvcfdi thresholds; "
                             "give a new file name")
        config = bench.config
        runs = Path(args.runs) if args.runs else out.with_name(out.name + ".runs")
        run_campaign(campaign, runs, bench, args.scheduler, args.workers,
                     progress=not args.no_progress, log=lambda m: print(m, file=sys.stderr),
                     firmware_dir=args.firmware)
        rows = ResultStore.read(runs)
        limits = config.required("fdi").residuals
        current = {name: lim.threshold for name, lim in limits.items()}
        gains = {name: (lim.adaptive.gain, lim.adaptive.rate_gain) for name, lim in limits.items()
                 if isinstance(lim.adaptive, AdaptiveThreshold)}
        shares = {name: (lim.adaptive.share, lim.adaptive.scale) for name, lim in limits.items()
                  if isinstance(lim.adaptive, SharedAdaptive)}
        noise = {name for name, lim in limits.items() if lim.noise is not None}
        designed = design_thresholds(rows, campaign.thresholds, current, gains, noise, shares)
        write_config(config.path, out, designed, campaign, campaign.thresholds.margin)
        warning = short_training(rows, campaign.thresholds.margin)
        if warning:
            print(f"tvcfdi thresholds: warning: {warning}", file=sys.stderr)
    except KeyboardInterrupt:
        print("tvcfdi thresholds: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130
    except (CampaignError, StoreError, ThresholdError, DeviceError, ValueError, OSError) as exc:
        return _fail("thresholds", exc)
    print(f"thresholds from campaign {campaign.name} (seeds {campaign.seeds[0]}..{campaign.seeds[-1]}, "
          f"margin {campaign.thresholds.margin:g}):")
    for name, (thr, pers, detail) in designed.items():
        gain = f", adaptive gain {detail['gain']:.4g}" if "gain" in detail else ""
        gain += f", rate gain {detail['rate_gain']:.4g} s" if "rate_gain" in detail else ""
        gain += f", shared-term scale {detail['scale']:.4g}" if "scale" in detail else ""
        gain += f", noise level {detail['noise_level']:.4g}" if "noise_level" in detail else ""
        print(f"  {name:<8} threshold {thr:<10.4g} persistence {pers:<5} (critical level {detail['level']:.4g}{gain})")
    print(f"  wrote {out}")
    return 0
