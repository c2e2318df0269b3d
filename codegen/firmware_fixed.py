"""``generate-firmware --arith q31``: the fixed-point variant of
:mod:`codegen.firmware`.

1. design (:func:`codegen.discrete.design.design_firmware`), realise in Q31
   (:func:`codegen.discrete.fixedpoint.design_fixed`) and render
   (:func:`codegen.c.q31.render_fixed`) into a temporary directory;
2. build the host library (gcc) and the Cortex-M7 object;
3. per case (the three experiments and the Section 6.3 faults): the C
   bit-identical to the bit-true model (:mod:`sim_harness.verify.fixed_reference`)
   on residuals, status words and chain signals; the residuals against the
   float64 reference on the same (dequantised) inputs below
   :data:`ACCURACY_LIMIT` of each threshold; the decisions (state, fault,
   fired mask of every status word) against the float32 C reference;
   no value at a saturation rail and every signal within its bound;
4. write the report, then move the files into ``DIR`` (:mod:`codegen.c.output`);
   any failure leaves it untouched.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from codegen.apps.fly_safe import fly_safe_banks
from codegen.c.build import (ACCURACY_LIMIT, ROOT, FirmwareError, build_host, build_m7, config_name)
from codegen.c.common import write
from codegen.c.float32 import signal_units
from codegen.c.q31 import render_fixed
from codegen.config import load_config
from codegen.discrete.design import design_firmware
from codegen.discrete.fixedpoint import design_fixed, observed_headroom, section_table
from sim_harness.sim.simulator import simulate
from sim_harness.verify.equivalence import DEFAULT_CASES, SCENARIOS
from sim_harness.verify.fixed_reference import FixedLibrary, run_fixed
from sim_harness.verify.reference import firmware_inputs, run_float32, run_float64
from codegen.c.output import check_writable, staged_output

DEFAULT_OUT_Q31 = ROOT / "generated" / "fly_safe_q31"
I32_MIN, I32_MAX = -(2**31), 2**31 - 1


@dataclass
class FixedCase:
    """One simulated case: bit-exactness, ``q31_f64`` (``axis.residual`` ->
    max |r_q31 - r_f64| / threshold), decision differences against float32
    (samples), rail hits (samples with a saturated value)."""

    name: str
    samples: int
    bit_exact: bool
    first_mismatch: int | None
    q31_f64: dict
    decision_diff: int
    diff_samples: list
    rail_hits: int
    run: object = None
    codes: object = None

    @property
    def worst(self):
        return max(self.q31_f64.values()) if self.q31_f64 else 0.0


@dataclass
class FixedSummary:
    fixed: object
    files: dict
    out: Path
    m7_size: dict | None
    state_size_m7: int | None
    cases: list = field(default_factory=list)
    observed: dict = field(default_factory=dict)

    @property
    def bit_exact(self):
        return all(c.bit_exact for c in self.cases)

    @property
    def worst(self):
        return max((c.worst for c in self.cases), default=0.0)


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


def run_fixed_cases(fixed, library, cases=None, config=None, seed=0, duration=None):
    """:func:`compare_fixed` on the simulated cases (default: the float32 generator's)."""
    out = []
    for name, experiment, scenario in (DEFAULT_CASES if cases is None else cases):
        log = simulate(config, experiment=experiment, scenario=(SCENARIOS / scenario) if scenario else None,
                       seed=seed, duration=duration, progress=False)
        out.append(compare_fixed(fixed, library, firmware_inputs(fixed.design, log), name))
    return out


def _report_vars(s):
    return {"cases": [{"name": c.name, "samples": c.samples, "bit_exact": "yes" if c.bit_exact else "NO",
                       "worst": f"{100 * c.worst:.2g}", "diff": c.decision_diff, "rails": c.rail_hits}
                      for c in s.cases],
            "observed": [{"name": k, "pct": f"{100 * v:.3g}"} for k, v in s.observed.items()],
            "m7": s.m7_size, "m7_state": s.state_size_m7, "limit_pct": f"{100 * ACCURACY_LIMIT:g}"}


def generate_fixed(config_path=None, out=DEFAULT_OUT_Q31, cases=None, log=print, arith="q31"):
    """Design, realise, render, build, verify, then replace ``out``; a :class:`FixedSummary`."""
    if arith != "q31":
        raise FirmwareError(f"--arith {arith}: not generated; see docs/fixedpoint.md (q15 precision)")
    check_writable(out)                  # refuse a user's directory before any work
    config = load_config(config_path)
    banks = fly_safe_banks(config)
    design = design_firmware(config, banks=banks)
    fixed = design_fixed(design, config)
    units = signal_units(banks)
    cfg_name = config_name(config)
    files = render_fixed(fixed, cfg_name, units)
    prefix = next(n for n in files if n.endswith(".c"))[:-2]
    with staged_output(out) as tmp:
        write(files, tmp)
        log(f"rendered {len(files)} files; building")
        lib = build_host(tmp, prefix)
        m7, state = build_m7(tmp, prefix)
        summary = FixedSummary(fixed, files, Path(out).resolve(), m7, state)
        log("equivalence check: q31 C vs bit-true model vs float64 and float32 on simulated runs")
        summary.cases = run_fixed_cases(fixed, FixedLibrary(lib, fixed, prefix), cases, config.path)
        summary.observed = observed_headroom(fixed, [c.run for c in summary.cases])
        bad = [c.name for c in summary.cases if not c.bit_exact]
        if bad:
            raise FirmwareError(f"q31 C and bit-true model differ on {bad}")
        if summary.worst >= ACCURACY_LIMIT:
            raise FirmwareError(f"q31 vs float64 residual difference {100 * summary.worst:.3g} % of a threshold "
                                f"exceeds {100 * ACCURACY_LIMIT:g} %")
        over = {k: v for k, v in summary.observed.items() if v > 1}
        if over or any(c.rail_hits for c in summary.cases):
            raise FirmwareError(f"signals beyond their worst-case bound {over} or saturated in simulation")
        files = render_fixed(fixed, cfg_name, units, report=_report_vars(summary))
        (tmp / "report.md").write_text(files["report.md"])
        summary.files = files
    return summary


def format_fixed_summary(s):
    d = s.fixed.design
    lines = [f"generate-firmware --arith q31: {d.name}, {len(d.axes)} axes, {d.sample_rate_hz:g} Hz, "
             f"digest {d.digest[:16]}, rounding {s.fixed.settings.rounding}",
             "  section                 Q (LSB 2^-f)  post kernel  |p|      ||1/A||1 headroom dB  coef err  "
             "noise rms (SI)"]
    for r in section_table(s.fixed):
        lines.append(f"  {r['name']:<23} f={r['q'][2:]:<10} {r['postshift']:>4} {r['kernel']:<6} {r['radius']:<8} "
                     f"{r['gain']:>8} {r['headroom']:>11} {r['coef']:>9}  {r['noise']}")
    if s.m7_size:
        m = s.m7_size
        lines.append(f"  Cortex-M7 object: text {m['text']} B, data {m['data']} B, bss {m['bss']} B; "
                     f"state {s.state_size_m7} B")
    for c in s.cases:
        lines.append(f"  {c.name:<32} {c.samples:>7} samples  bit-exact {'yes' if c.bit_exact else 'NO '}  "
                     f"q31 vs float64 max {100 * c.worst:.2g} % of threshold  decisions != float32: "
                     f"{c.decision_diff}  saturated: {c.rail_hits}")
    worst_obs = max(s.observed.values(), default=0.0)
    lines.append(f"  equivalence: {'PASS' if s.bit_exact else 'FAIL'}; worst q31 vs float64 "
                 f"{100 * s.worst:.2g} % of a threshold (limit {100 * ACCURACY_LIMIT:g} %); largest observed "
                 f"|value| {100 * worst_obs:.3g} % of its worst-case bound")
    lines.append(f"  wrote {s.out}")
    return "\n".join(lines)
