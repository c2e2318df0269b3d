"""``generate-firmware --arith q31``: the generation pipeline
(:func:`tvcfdi.pipeline.generate`, ``arith="q31"``) applied to the Fly Safe
bench, verified on the bench twin's cases: the C bit-identical to the
bit-true model (:mod:`sim_harness.verify.fixed_reference`), within
:data:`~codegen.c.build.ACCURACY_LIMIT` of each threshold of float64, the
decisions against float32 counted, no value saturated
(:mod:`sim_harness.verify.fixed_equivalence`). ``DIR`` is replaced only
after every check passed.
"""
from __future__ import annotations

from tvcfdi import pipeline
from codegen.apps.fly_safe import fly_safe_banks
from codegen.c.build import ACCURACY_LIMIT, ROOT, FirmwareError
from codegen.c.output import check_writable
from codegen.config import load_config
from codegen.discrete.fixedpoint import section_table
from sim_harness.verify.equivalence import DEFAULT_CASES, bench_cases, bench_inputs
from sim_harness.verify.fixed_equivalence import compare_fixed

DEFAULT_OUT_Q31 = ROOT / "generated" / "fly_safe_q31"


def run_fixed_cases(fixed, library, cases=None, config=None, seed=0, duration=None):
    """:func:`~sim_harness.verify.fixed_equivalence.compare_fixed` on the bench
    cases (default: the float32 generator's)."""
    return [compare_fixed(fixed, library, x, name)
            for name, x in bench_inputs(fixed.design, DEFAULT_CASES if cases is None else cases, seed, config,
                                        duration)]


def generate_fixed(config_path=None, out=DEFAULT_OUT_Q31, cases=None, log=print, arith="q31"):
    """Design, realise, render, build, verify, then replace ``out``; a :class:`~tvcfdi.pipeline.FixedSummary`."""
    if arith != "q31":
        raise FirmwareError(f"--arith {arith}: not generated; see docs/fixedpoint.md (q15 precision)")
    check_writable(out)                  # refuse a user's directory before any work
    config = load_config(config_path)
    return pipeline.generate(config, fly_safe_banks(config), out, arith="q31", log=log,
                             cases=bench_cases(config.path, cases))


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
