"""``tvcfdi identify LOG... --out params.toml``: identify the current loop
(Eq. 2) and/or the nozzle side of Eq. 4 (theta -> beta, y_a) from bench logs, write a full
configuration with the new ``[axes.<axis>.identified]`` table (every other
table copied verbatim from ``--config``, provenance in comments) and a
Markdown report with PNG plots next to it (``<out stem>_report.md``).

Each LOG is a simulator/bench log (``.npz`` or ``.csv``, docs/log-format.md).
Which test it is comes from its metadata (``ident_current_loop``,
``ident_mechanical``) or ``--test``; otherwise a demand below 1 A means the
current-loop test. Exit status 2 with a message naming the log and what is
missing for a log that cannot be used.
"""
from __future__ import annotations

import math
import os
import re
from pathlib import Path

from .config import AXIS_PARAMETERS, DEFAULT_CONFIG, MAGNITUDE_RANGE, finite_positive, load_config
from .identify import IdentificationError, identify_current_loop, identify_mechanical


def add_arguments(p):
    p.add_argument("logs", nargs="+", metavar="LOG", help="identification log(s), .npz or .csv")
    p.add_argument("--out", required=True, help="parameter file to write (a full configuration TOML)")
    p.add_argument("--config", help="configuration to start from (default: configs/fly_safe.toml)")
    p.add_argument("--axis", default="pitch", help="TVC axis the logs exercise (default pitch)")
    p.add_argument("--test", choices=["auto", "current_loop", "mechanical"], default="auto",
                   help="which test the logs are (default: from the log metadata / demand level)")
    p.add_argument("--fix", action="append", default=[], metavar="NAME=VALUE",
                   help="known value of a held parameter (k_e, L_a, J_e for the mechanical test; K_p), e.g. --fix k_e=33.85")
    p.add_argument("--no-report", action="store_true", help="skip the Markdown/PNG report")


def _detect(log, axis, forced):
    if forced != "auto":
        return forced
    exp = str(getattr(log, "meta", {}).get("experiment", ""))
    if "current_loop" in exp:
        return "current_loop"
    if "mechanical" in exp:
        return "mechanical"
    import numpy as np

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


def identified_table(axis, values, results):
    """The TOML text of ``[axes.<axis>.identified]`` with provenance comments."""
    prov = {}
    for r in results:
        for n, e in r.estimates.items():
            if e.fixed:
                prov.setdefault(n, f"fixed ({r.experiment} test): {e.note.split(':')[0]}")
            else:
                prov[n] = (f"identified from {r.source} ({r.experiment} test), "
                           f"1-sigma {e.std:.3g} ({100 * e.rel_std:.2f} %)")
                if e.note.startswith("NOT identifiable"):
                    prov[n] += ("; NOT identifiable to the target from this experiment: the value "
                                "consistent with the identified a0, a1, c0, c1 (report)")
    lines = [f"[axes.{axis}.identified]",
             "# Written by `tvcfdi identify`; parameters without a comment are the input configuration's."]
    for n in AXIS_PARAMETERS:
        note = prov.get(n, "from the input configuration (not identified)")
        lines.append(f"{n} = {values[n]!r:<24} # {AXIS_PARAMETERS[n]:<10} {note}")
    return "\n".join(lines) + "\n"


def replace_table(text, header, new_block):
    """``text`` with the TOML table ``[header]`` (up to the next table header)
    replaced by ``new_block``; appended if absent."""
    pat = re.compile(r"^\[" + re.escape(header) + r"\]\s*$", re.M)
    m = pat.search(text)
    if m is None:
        return text.rstrip("\n") + "\n\n" + new_block
    nxt = re.compile(r"^\s*\[", re.M).search(text, m.end())
    end = nxt.start() if nxt else len(text)
    # keep the comment lines that introduce the next table with it
    block = text[m.start():end]
    tail_comments = re.search(r"(\n(?:#[^\n]*\n|\s*\n)*)\Z", block)
    keep = tail_comments.group(1) if tail_comments else "\n"
    return text[:m.start()] + new_block + keep.lstrip(" ") + text[end:]


def run(args) -> int:
    from sim_harness import load_log
    from sim_harness.errors import LogError

    cfg_path = Path(args.config) if args.config else DEFAULT_CONFIG
    cfg = load_config(cfg_path)
    if args.axis not in cfg.axes:
        raise ValueError(f"{cfg_path}: no axis {args.axis!r}; axes: {sorted(cfg.axes)}")
    known = _parse_fix(args.fix)
    prior = dict(cfg.axes[args.axis])
    prior.update(known)
    values = dict(prior)
    results = []
    for path in args.logs:
        try:
            log = load_log(path)
        except LogError as exc:
            raise IdentificationError(f"cannot read the log {exc}") from None
        except (OSError, ValueError) as exc:
            raise IdentificationError(f"{path}: cannot read the log ({exc})") from None
        test = _detect(log, args.axis, args.test)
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
    out = Path(args.out)
    text = Path(cfg_path).read_text()
    header = (f"# Parameters identified by `tvcfdi identify` from {', '.join(Path(p).name for p in args.logs)}\n"
              f"# (axis {args.axis}), starting from {cfg_path}. Everything but [axes.{args.axis}.identified]\n"
              "# is copied from that file.\n")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    try:                        # checked as a configuration before it replaces anything
        tmp.write_text(header + replace_table(text, f"axes.{args.axis}.identified",
                                              identified_table(args.axis, values, results)))
        load_config(tmp)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    print(f"wrote {out}")
    for r in results:
        print(f"  {r.source}: {r.experiment} test, NRMSE "
              + ", ".join(f"{k} {100 * v:.2f} %" for k, v in r.nrmse.items()))
        for e in r.estimates.values():
            if not e.fixed:
                print(f"    {e.name:4s} = {e.value:.6g} {e.unit} +- {100 * e.rel_std:.2f} %")
    if not args.no_report:
        rep = write_report(results, out.with_name(out.stem + "_report.md"), values)
        print(f"wrote {rep}")
    return 0


def write_report(results, path, values):
    """Markdown report (estimates with 1-sigma, NRMSE, identifiability, fixed
    parameters and why) with one PNG per test: measured vs model outputs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fig_dir = path.with_name(path.stem + "_figures")
    fig_dir.mkdir(parents=True, exist_ok=True)
    md = ["# Parameter identification report", ""]
    for r in results:
        md += [f"## {r.source}: {r.experiment.replace('_', ' ')} test, axis {r.axis}", "",
               "| parameter | value | 1-sigma | unit | status |", "|---|---|---|---|---|"]
        for e in r.estimates.values():
            status = e.note if e.fixed else "estimated"
            sd = "-" if e.fixed else f"{e.std:.3g} ({100 * e.rel_std:.2f} %)"
            md.append(f"| {e.name} | {e.value:.6g} | {sd} | {e.unit} | {status} |")
        for e in r.nuisance.values():
            md.append(f"| {e.name} | {e.value:.4g} | {e.std:.2g} | {e.unit} | nuisance {e.note} |")
        md += ["", "Fit quality (NRMSE = ||y - y_model|| / ||y - mean y||): "
               + ", ".join(f"{k} {100 * v:.2f} %" for k, v in r.nrmse.items()), "",
               "Identifiability:", ""] + [f"* {f}" for f in (r.identifiability or ["no finding"])]
        names, corr = r.correlation
        md += ["", "Correlation of the estimates:", "", "| | " + " | ".join(names) + " |",
               "|---" * (len(names) + 1) + "|"]
        md += [f"| {a} | " + " | ".join(f"{corr[i, j]:+.2f}" for j in range(len(names))) + " |"
               for i, a in enumerate(names)]
        outs = list(r.simulated)
        fig, axs = plt.subplots(len(outs), 1, figsize=(9, 2.4 * len(outs)), sharex=True, squeeze=False)
        for ax, o in zip(axs[:, 0], outs):
            ax.plot(r.time, r.measured[o], lw=0.8, label="measured")
            ax.plot(r.time, r.simulated[o], lw=0.8, label="model")
            ax.set_ylabel(o)
            ax.legend(loc="upper right", fontsize=8)
        axs[-1, 0].set_xlabel("time (s)")
        fig.suptitle(f"{r.source}: {r.experiment} (NRMSE "
                     + ", ".join(f"{k} {100 * v:.1f} %" for k, v in r.nrmse.items()) + ")")
        fig.tight_layout()
        png = fig_dir / f"{Path(r.source).stem}_{r.experiment}.png"
        fig.savefig(png, dpi=90)
        plt.close(fig)
        md += ["", f"![{r.experiment}]({fig_dir.name}/{png.name})", ""]
    md += ["## Parameters written", "", "| parameter | value |", "|---|---|"]
    md += [f"| {n} | {values[n]:.6g} |" for n in AXIS_PARAMETERS]
    path.write_text("\n".join(md) + "\n")
    return path
