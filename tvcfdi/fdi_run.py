"""What the generated FDI gave on one run, as plain arrays: the object the
figures (:mod:`tvcfdi.plots`), the replay's Parquet tables
(:mod:`tvcfdi.replay`) and the campaign metrics read.

Per sample ``k`` at ``time[k]`` (s, the FDI period apart): ``residuals[k]``
in each residual's unit (batch order of the design), ``status[k]`` one
uint32 word per bank (:mod:`codegen.discrete.evaluation`), and per residual
column the threshold it was compared with: a float (fixed) or an ``(n,)``
trace (adaptive, bit-exact from the C's own chain signals).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from codegen.discrete.evaluation import DETECTED, ISOLATED, NOT_ISOLABLE, STATE_NAMES, status_field
from sim_harness.verify.reference import run_float32, threshold_traces


@dataclass
class FdiRun:
    """The FDI's outputs on one run of ``design``
    (:class:`codegen.discrete.design.FirmwareDesign`); see the module docstring."""

    design: object
    time: np.ndarray
    residuals: np.ndarray
    status: np.ndarray
    thresholds: list

    def __len__(self):
        return int(self.time.size)

    def threshold_matrix(self):
        """``(n, n_residuals)`` float64: every threshold as a trace."""
        n = len(self)
        return np.column_stack([np.broadcast_to(np.asarray(t, np.float64), (n,)) for t in self.thresholds]
                               or [np.zeros(n)])

    def adaptive(self, column):
        """True when residual ``column``'s threshold moves (an adaptive trace)."""
        return np.ndim(self.thresholds[column]) == 1

    def banks(self):
        """``[(axis, bank design, residual columns, status column)]`` in batch order."""
        out, col, scol = [], 0, 0
        for ax in self.design.axes:
            for b in ax.banks:
                out.append((ax.name, b, list(range(col, col + len(b.sections))), scol))
                col += len(b.sections)
                scol += 1
        return out

    def state(self, status_column):
        """``(n,)`` int: the bank's state field (healthy .. inhibited)."""
        return status_field(np.asarray(self.status[:, status_column], np.uint32), "state").astype(np.int64)

    def alarm(self, status_column):
        """``(n,)`` bool: the bank alarms (detected, isolated or not isolable)."""
        s = self.state(status_column)
        return (s == DETECTED) | (s == ISOLATED) | (s == NOT_ISOLABLE)

    def verdicts(self, status_column, bank):
        """``(n,)`` str: the bank's verdict per sample ("healthy", "isolated: beta (f2_MA)", ...)."""
        word = np.asarray(self.status[:, status_column], np.uint32)
        state = self.state(status_column)
        fault = status_field(word, "fault").astype(np.int64)
        multiple = status_field(word, "multiple").astype(bool)
        names = np.array(STATE_NAMES, dtype=object)[state]
        iso = state == ISOLATED
        for k in np.flatnonzero(iso):
            f = int(fault[k])
            label = bank.logic.faults[f] if f < len(bank.logic.faults) else f"fault {f}"
            names[k] = f"isolated: {label}" + (" (or several)" if multiple[k] else "")
        return names


def reference_run(design, inputs, time=None):
    """The bit-exact float32 reference of ``design`` on ``inputs`` (n, n_raw)
    SI as an :class:`FdiRun` (adaptive thresholds from its own chain signals);
    ``time`` defaults to ``k * design.sample_time``."""
    ref = run_float32(design, inputs)
    n = ref.residuals.shape[0]
    t = np.arange(n) * design.sample_time if time is None else np.asarray(time, float)
    return FdiRun(design, t, ref.residuals, ref.status, threshold_traces(design, ref.signals))
