"""The node's check of a parameter record (docs/update.md, post-update check),
in Python, bit-exact with the generated ``fdi_<name>_update_check``.

A record committed just before the step of sample ``k`` (its static checks
passed: plausible, finite, stable) starts a check of its axis:

* reference: the steps ``k .. k + R - 1`` run with the old coefficients; a
  bank alarming (detected, isolated, not isolable; any bank: a record of one
  axis reaches the other axes' input maps through its partner gains) ends the
  check, the record *withheld*; else each residual's peak persistence counter
  is its reference level, and the new coefficients are in force from the step
  of ``k + R`` on;
* probation: the next ``P`` steps; a bank alarming rolls the old coefficients
  back from the next step on (*alarm*); after the last one, a residual whose
  peak counter passed both its reference peak and ``level x persistence``
  rolls them back too (*level*); otherwise they stay (*passed*).

While a check runs, a record for the same axis is *busy*.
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


def update_table(design, axis, values, busy=False):
    """The commit's result before the check (the C's order: implausible, busy,
    then the coefficients' nonfinite / unstable), and if applied the axis's new
    table ``(term_b, res_a, extras)`` as the C computes it (float32)."""
    ax = design.axes[axis]
    limits = parameter_limits([(n, dict(ax.parameters)[n]) for n in ax.update.inputs], design.settings.update_limits)
    if plausible(limits, values):
        return "implausible", None
    if busy:
        return "busy", None
    tb, ta, verdict = coefficients.float32_table(ax.update, values)
    if verdict != coefficients.OK:
        return verdict, None             # "nonfinite" or "unstable", as RESULTS names them
    extras = {k: np.float32(v) for k, v in coefficients.execute_extras(ax.update, values).items()}
    return "applied", (tb, ta, extras)


def _generated(design, axis):
    """The axis's table as generated: its sections' float32 rows and the design's extras."""
    ax = design.axes[axis]
    secs = [s for b in ax.banks for s in b.sections]
    extras = {k: np.float32(v) for k, v in coefficients.execute_extras(ax.update, dict(ax.parameters)).items()}
    return np.concatenate([s.float32()[0] for s in secs]), np.array([s.float32()[1] for s in secs]), extras


class _Run:
    """The run of the schedule so far: alarms and counters per sample, recomputed on a change."""

    def __init__(self, design, inputs):
        self.design, self.inputs, self.schedule = design, inputs, []
        self.update()

    def update(self):
        self.res, self.status, self.counts = run_float32_switched(self.design, self.inputs, self.schedule,
                                                                  counters=True)
        state = status_field(self.status, "state")
        self.alarm = ((state == DETECTED) | (state == ISOLATED) | (state == NOT_ISOLABLE)).any(axis=1)

    def switch(self, sample, axis, table):
        self.schedule.append((sample, axis, *table))
        self.update()


def checked_run(design, inputs, records):
    """``records`` {sample: [(axis index, parameter values)]}, each committed with
    a fresh revision just before that sample's step. Returns (residuals,
    status, [:class:`CheckedRecord`] in commit order), as the node computes them.

    Checks of different axes may overlap: the events (commits, swaps,
    rollbacks) are taken in time order, each on the run with every switch
    before it."""
    ref_n, prob_n, levels = check_windows(design)
    lv = np.concatenate([np.array(v) for v in levels])
    n = np.asarray(inputs).shape[0]
    run = _Run(design, inputs)
    table = [_generated(design, a) for a in range(len(design.axes))]
    out = []
    active = {}                         # axis -> [record index, phase, start, reference peaks, old table]
    commits = [(k, axis, values) for k in sorted(records) for axis, values in records[k]]
    ci = 0
    for step in range(n + 1):
        # the checks' decisions after step - 1 (the C's update_check), then the commits before this step
        if step > 0:
            j = step - 1
            for axis in sorted(active):
                idx, phase, start, ref, old = active[axis]
                rec = out[idx]
                if phase == "reference":
                    if run.alarm[j]:
                        out[idx] = CheckedRecord(rec.sample, axis, rec.result, "withheld")
                        del active[axis]
                    elif j == start + ref_n - 1:
                        ref = run.counts[start:j + 1].max(axis=0)
                        new = active[axis][4]
                        active[axis] = [idx, "probation", step, ref, table[axis]]
                        table[axis] = new
                        run.switch(step, axis, new)
                        out[idx] = CheckedRecord(rec.sample, axis, rec.result, None, step)
                elif phase == "probation":
                    back = None
                    if run.alarm[j]:
                        back, outcome = step, "alarm"
                    elif j == start + prob_n - 1:
                        peak = run.counts[start:j + 1].max(axis=0)
                        if (peak > np.maximum(ref, lv)).any():
                            back, outcome = step, "level"
                        else:
                            outcome = "passed"
                    else:
                        continue
                    out[idx] = CheckedRecord(rec.sample, axis, rec.result, outcome, rec.swap, back)
                    del active[axis]
                    if back is not None:
                        table[axis] = old
                        run.switch(step, axis, old)
        while ci < len(commits) and commits[ci][0] == step:
            k, axis, values = commits[ci]
            ci += 1
            result, new = update_table(design, axis, values, axis in active)
            out.append(CheckedRecord(k, axis, result))
            if result == "applied":
                active[axis] = [len(out) - 1, "reference", k, None, new]
    return run.res, run.status, out
