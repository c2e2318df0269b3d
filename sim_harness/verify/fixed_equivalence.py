"""q31-vs-Python equivalence of the generated fixed-point FDI on given inputs.

Per case: the C bit-identical to the bit-true model
(:mod:`sim_harness.verify.fixed_reference`) on residuals, status words and
chain signals; the residuals against the float64 reference on the same
(dequantised) inputs, as a fraction of each threshold; the decisions
(state, fault, fired mask of every status word) against the float32
reference; and the samples where a value sits at a saturation rail.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_harness.verify.fixed_reference import run_fixed
from sim_harness.verify.reference import run_float32, run_float64

I32_MIN, I32_MAX = -(2**31), 2**31 - 1


@dataclass
class FixedCase:
    """One case: bit-exactness, ``vs_float64`` (``axis.residual`` ->
    max |r_q31 - r_f64| / threshold), decision differences against float32
    (samples), rail hits (samples with a saturated value)."""

    name: str
    samples: int
    bit_exact: bool
    first_mismatch: int | None
    vs_float64: dict
    decision_diff: int
    diff_samples: list
    rail_hits: int
    run: object = None
    codes: object = None

    @property
    def worst(self):
        return max(self.vs_float64.values()) if self.vs_float64 else 0.0


def decisions(status):
    """State, fault and fired fields of status words (the MULTIPLE bit follows the fired mask)."""
    return np.asarray(status, np.uint32) & np.uint32(0xFFF7)


def compare_fixed(fixed, library, inputs_si, name="case"):
    """One case (see the module docstring) on SI readings ``(n, n_raw_total)``."""
    d = fixed.design
    codes = fixed.codes(inputs_si)
    dev = library.run(codes)
    ref = run_fixed(fixed, codes)
    rows = ~((dev.residuals == ref.residuals).all(axis=1) & (dev.signals == ref.signals).all(axis=1)
             & (dev.status == ref.status).all(axis=1))
    first = int(np.argmax(rows)) if rows.any() else None
    si = fixed.dequantised(codes)
    f64 = run_float64(d, si)
    f32 = run_float32(d, si)
    err = np.abs(ref.residuals_si(fixed) - f64.residuals)
    ratio = {f"{a}.{r}": float(err[:, j].max() / d.threshold(a, r)) if err.size else 0.0
             for j, (a, _, r) in enumerate(d.residuals)}
    diff = (decisions(ref.status) != decisions(f32.status)).any(axis=1)
    rails = ((ref.residuals == I32_MAX) | (ref.residuals == I32_MIN)).any(axis=1) | \
        ((ref.signals == I32_MAX) | (ref.signals == I32_MIN)).any(axis=1)
    return FixedCase(name, int(codes.shape[0]), not rows.any(), first, ratio, int(diff.sum()),
                     [int(k) for k in np.flatnonzero(diff)[:20]], int(rails.sum()), ref, codes)
