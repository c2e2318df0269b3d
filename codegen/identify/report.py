"""The outputs of an identification: the ``[axes.<axis>.identified]`` TOML
table with provenance, its splice into a configuration, and the Markdown
report's text (its figures: :mod:`tvcfdi.plots`)."""
from __future__ import annotations

import re

from codegen.config import AXIS_PARAMETERS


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


#: the report's first line: a later run replaces a report that begins with it, and no other file
REPORT_HEADER = "# Parameter identification report"


def report_markdown(results, values, figures):
    """The Markdown report: estimates with 1-sigma, NRMSE, identifiability,
    fixed parameters and why, the written values; ``figures[i]`` the relative
    path of result ``i``'s figure (measured vs model, zoom, error)."""
    md = [REPORT_HEADER, "", "Written by `tvcfdi identify`; a later run into the same name replaces it.", ""]
    for r, figure in zip(results, figures):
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
        md += ["", f"![{r.experiment}: measured and model, a zoom, the error]({figure})", ""]
    md += ["## Parameters written", "", "| parameter | value |", "|---|---|"]
    md += [f"| {n} | {values[n]:.6g} |" for n in AXIS_PARAMETERS]
    return "\n".join(md) + "\n"
