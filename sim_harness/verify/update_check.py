"""The node's check of a parameter record (docs/update.md, post-update check),
in Python, bit-exact with the generated ``fdi_<name>_update_check``.

A record committed just before the step of sample ``k`` (its static checks
passed: plausible, finite, stable) starts a check of its axis:

* reference: the steps ``k .. k + R - 1`` run with the old coefficients; a
  bank of the axis alarming (detected, isolated, not isolable) there ends the
  check, the record *withheld*; else each residual's peak persistence counter
  is its reference level, and the new coefficients are in force from the
  step of ``k + R`` on;
* probation: the next ``P`` steps; a bank alarming rolls the old coefficients
  back from the next step on (*alarm*); after the last one, a residual whose
  peak counter passed both its reference peak and ``level x persistence``
  rolls them back too (*level*); otherwise they stay (*passed*).

While a check runs, a record for the same axis is *busy*. The axes are
independent: an axis's outputs depend on its own coefficients only.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from codegen.c.update import check_windows, parameter_limits, plausible
from codegen.discrete import coefficients
from codegen.discrete.evaluation import DETECTED, ISOLATED, NOT_ISOLABLE, status_field
from sim_harness.verify.reference import run_float32_switched


@dataclass(frozen=True)
class CheckedRecord:
    """One record: committed before ``sample``'s step, the commit's ``result``
    (a name of :data:`codegen.c.update.RESULTS`), the check's ``outcome``
    (passed, withheld, alarm, level; None: it ran past the inputs), the sample
    from whose step the new coefficients are in force (``swap``) and the old
    ones again (``rollback``)."""

    sample: int
    axis: int
    result: str
    outcome: str | None = None
    swap: int | None = None
    rollback: int | None = None


def _verdict(design, axis, values, busy):
    """The commit's result (the C's order: implausible, busy, then the
    coefficients' nonfinite / unstable), and the float32 table if applied."""
    ax = design.axes[axis]
    limits = parameter_limits([(n, dict(ax.parameters)[n]) for n in ax.update.inputs], design.settings.update_limits)
    if plausible(limits, values):
        return "implausible", None
    if busy:
        return "busy", None
    tb, ta, verdict = coefficients.float32_table(ax.update, values)
    if verdict != coefficients.OK:
        return verdict, None             # "nonfinite" or "unstable", as RESULTS names them
    return "applied", (tb, ta)


def checked_run(design, inputs, records):
    """``records`` {sample: [(axis index, parameter values)]}, each committed with
    a fresh revision just before that sample's step. Returns (residuals,
    status, [:class:`CheckedRecord`] in commit order), as the node computes them."""
    ref_n, prob_n, levels = check_windows(design)
    n = np.asarray(inputs).shape[0]
    banks = [[j for j, (a, _) in enumerate(design.banks) if a == ax.name] for ax in design.axes]
    cols = [[j for j, (a, _, _) in enumerate(design.residuals) if a == ax.name] for ax in design.axes]
    schedule, out = [], []
    run = run_float32_switched(design, inputs, schedule, counters=True)
    busy_until = [-1] * len(design.axes)
    table = [None] * len(design.axes)          # the coefficients in force (None: the generated ones)
    for k in sorted(records):
        for axis, values in records[k]:
            result, new = _verdict(design, axis, values, k <= busy_until[axis])
            if result != "applied":
                out.append(CheckedRecord(k, axis, result))
                continue
            _, status, counts = run
            state = status_field(status[:, banks[axis]], "state")
            alarm = ((state == DETECTED) | (state == ISOLATED) | (state == NOT_ISOLABLE)).any(axis=1)
            lv = np.array(levels[axis])
            ref_end = k + ref_n
            hits = np.flatnonzero(alarm[k:min(ref_end, n)])
            if hits.size:
                busy_until[axis] = k + int(hits[0])
                out.append(CheckedRecord(k, axis, result, "withheld"))
                continue
            if ref_end > n:
                busy_until[axis] = n
                out.append(CheckedRecord(k, axis, result))
                continue
            reference = counts[k:ref_end][:, cols[axis]].max(axis=0)
            old = table[axis]
            schedule.append((ref_end, axis, *new))
            table[axis] = new
            run = run_float32_switched(design, inputs, schedule, counters=True)
            _, status, counts = run
            state = status_field(status[:, banks[axis]], "state")
            alarm = ((state == DETECTED) | (state == ISOLATED) | (state == NOT_ISOLABLE)).any(axis=1)
            end = ref_end + prob_n - 1
            hits = np.flatnonzero(alarm[ref_end:min(end + 1, n)])
            if hits.size:
                back, outcome = ref_end + int(hits[0]) + 1, "alarm"
            elif end >= n:
                busy_until[axis] = n
                out.append(CheckedRecord(k, axis, result, None, ref_end))
                continue
            else:
                peak = counts[ref_end:end + 1][:, cols[axis]].max(axis=0)
                back, outcome = (end + 1, "level") if (peak > np.maximum(reference, lv)).any() else (None, "passed")
            busy_until[axis] = (back - 1) if back is not None else end
            if back is not None:
                if old is None:
                    secs = [s for b in design.axes[axis].banks for s in b.sections]
                    old = (np.concatenate([s.float32()[0] for s in secs]), np.array([s.float32()[1] for s in secs]))
                schedule.append((back, axis, *old))
                table[axis] = old
                run = run_float32_switched(design, inputs, schedule, counters=True)
            out.append(CheckedRecord(k, axis, result, outcome, ref_end, back))
    res, status, _ = run
    return res, status, out
