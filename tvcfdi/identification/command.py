"""``tvcfdi identify LOG... --out params.toml``: identify the current loop
(Eq. 2) and/or the nozzle side of Eq. 4 (theta -> beta, y_a) from bench logs, write a full
configuration with the new ``[axes.<axis>.identified]`` table (every other
table copied verbatim from --config, provenance in comments) and a
Markdown report with PNG plots next to it (<out stem>_report.md and
<out stem>_report_figures/).

The tool writes only files it wrote before: an existing --out must begin
with the line this command writes first, the report likewise, the figures
directory must be its own (exit 2 otherwise, nothing written).

Each LOG is a simulator/bench log in any format --format reads (docs/log-format.md).
Which test it is comes from its metadata (``ident_current_loop``,
``ident_mechanical``) or ``--test``; otherwise a demand below 1 A means the
current-loop test. Exit status 2 with a message naming the log and what is
missing for a log that cannot be used.
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

from codegen.c.output import check_own_file, check_writable, staged_output
from codegen.config.files import write_atomic
from codegen.config import AXIS_PARAMETERS, DEFAULT_CONFIG, MAGNITUDE_RANGE, finite_positive, load_config
from codegen.identify.estimators import IdentificationError, identify_current_loop, identify_mechanical
from codegen.identify.report import REPORT_HEADER, identified_table, replace_table, report_markdown
from sim_harness.sim.errors import LogError
from tvcfdi.logs import add_arguments as add_log_arguments
from tvcfdi.logs import read_log

TOOL = "tvcfdi identify"
#: the first line of every parameter file this command writes (its ownership mark)
HEADER = "# Parameters identified by `tvcfdi identify`"


def add_arguments(p):
    p.add_argument("logs", nargs="+", metavar="LOG", help="identification log(s), any format --format reads")
    p.add_argument("--out", required=True, help="parameter file to write (a full configuration TOML)")
    p.add_argument("--config", help="configuration to start from (default: configs/fly_safe.toml)")
    p.add_argument("--axis", default="pitch", help="TVC axis the logs exercise (default pitch)")
    p.add_argument("--test", choices=["auto", "current_loop", "mechanical"], default="auto",
                   help="which test the logs are (default: from the log metadata / demand level)")
    p.add_argument("--fix", action="append", default=[], metavar="NAME=VALUE",
                   help="known value of a held parameter (k_e, L_a, J_e for the mechanical test; K_p), e.g. --fix k_e=33.85")
    p.add_argument("--no-report", action="store_true", help="skip the Markdown/PNG report")
    add_log_arguments(p)
    p.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")


def _detect(log, axis, forced):
    if forced != "auto":
        return forced
    exp = str(getattr(log, "meta", {}).get("experiment", ""))
    if "current_loop" in exp:
        return "current_loop"
    if "mechanical" in exp:
        return "mechanical"
    for name in (f"{axis}.i_cmd", f"{axis}.i_ref_raw"):
        if name in log.columns:
            return "current_loop" if np.nanmax(np.abs(np.asarray(log[name], float))) < 1.0 else "mechanical"
    raise IdentificationError(f"cannot tell which test the log is: no column {axis}.i_cmd or {axis}.i_ref_raw")


def _parse_fix(items):
    out = {}
    for it in items:
        name, sep, val = it.partition("=")
        if not sep or name not in AXIS_PARAMETERS:
            raise ValueError(f"--fix {it!r}: expected NAME=VALUE with NAME in {sorted(AXIS_PARAMETERS)}")
        try:
            num = float(val)
        except ValueError:
            raise ValueError(f"--fix {it!r}: {val!r} is not a number") from None
        out[name] = finite_positive(num, f"--fix {name}", MAGNITUDE_RANGE,
                                    error=lambda k, why: ValueError(f"{k}: {why}"))
        if name == "eta" and num > 1:
            raise ValueError(f"--fix eta: efficiency {num!r} exceeds 1")
    return out


def _outputs(out, report):
    """``(report path, figures directory)`` beside ``out``; every one checked
    writable (:mod:`codegen.c.output`) before anything is read or written."""
    rep = out.with_name(out.stem + "_report.md")
    figs = out.with_name(out.stem + "_report_figures")
    check_own_file(out, HEADER, TOOL)
    if report:
        check_own_file(rep, REPORT_HEADER, TOOL)
        check_writable(figs)
    return rep, figs


def cmd_identify(args) -> int:
    from tvcfdi import plots  # lazy: matplotlib, only when a report is drawn

    started = time.monotonic()

    def progress(message):
        if not args.no_progress:
            print(f"{TOOL}: [{time.monotonic() - started:5.1f} s] {message}", file=sys.stderr, flush=True)

    cfg_path = Path(args.config) if args.config else DEFAULT_CONFIG
    out = Path(args.out)
    rep_path, fig_dir = _outputs(out, not args.no_report)
    cfg = load_config(cfg_path)
    if args.axis not in cfg.axes:
        raise ValueError(f"{cfg_path}: no axis {args.axis!r}; axes: {sorted(cfg.axes)}")
    known = _parse_fix(args.fix)
    prior = dict(cfg.axes[args.axis])
    prior.update(known)
    values = dict(prior)
    results = []
    for path in args.logs:
        progress(f"reading {path}")
        try:
            log = read_log(path, args.format, args.mapping, args.config, args.dbc)
        except LogError as exc:
            raise IdentificationError(f"cannot read the log {exc}") from None
        except (OSError, ValueError) as exc:
            raise IdentificationError(f"{path}: cannot read the log ({exc})") from None
        test = _detect(log, args.axis, args.test)
        progress(f"identifying the {test.replace('_', ' ')} test from {Path(path).name} ({len(log)} rows)")
        if test == "current_loop":
            r = identify_current_loop(log, args.axis, prior=prior, source=Path(path).name)
        else:
            r = identify_mechanical(log, args.axis, prior=prior, source=Path(path).name, known=known)
        results.append(r)
        values.update(r.values())
    for n, v in values.items():
        if not (math.isfinite(v) and v > 0) or (n == "eta" and v > 1):
            raise IdentificationError(f"identified {n} = {v!r} is not a usable value "
                                      f"({'eta must be in (0, 1]' if n == 'eta' else 'must be finite and positive'})")
    text = Path(cfg_path).read_text()
    header = (f"{HEADER} from {', '.join(Path(p).name for p in args.logs)}\n"
              f"# (axis {args.axis}), starting from {cfg_path}. Everything but [axes.{args.axis}.identified]\n"
              "# is copied from that file.\n")
    params = header + replace_table(text, f"axes.{args.axis}.identified", identified_table(args.axis, values, results))
    out.parent.mkdir(parents=True, exist_ok=True)

    def checked_params(tmp):
        tmp.write_text(params)
        load_config(tmp)

    if args.no_report:
        write_atomic(out, checked_params)           # checked as a configuration before it replaces anything
    else:
        progress("drawing the report's figures")
        with staged_output(fig_dir, TOOL) as stage:   # the figures move in only if everything was written
            names = [f"{Path(r.source).stem}_{r.experiment}.png" for r in results]
            for r, name in zip(results, names):
                plots.write_identification_figure(r, stage / name)
            write_atomic(out, checked_params)
            write_atomic(rep_path, report_markdown(results, values, [f"{fig_dir.name}/{n}" for n in names]))
    print(f"wrote {out}")
    for r in results:
        print(f"  {r.source}: {r.experiment} test, NRMSE "
              + ", ".join(f"{k} {100 * v:.2f} %" for k, v in r.nrmse.items()))
        for e in r.estimates.values():
            if not e.fixed:
                print(f"    {e.name:4s} = {e.value:.6g} {e.unit} +- {100 * e.rel_std:.2f} %")
    if not args.no_report:
        print(f"wrote {rep_path} and {fig_dir}")
    return 0
