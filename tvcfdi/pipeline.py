"""The one generation pipeline: a configuration and its residual banks ->
a verified C project. ``generate-firmware`` is it applied to the Fly Safe
bench; ``tvcfdi generate`` to a user's model.

1. design (:func:`codegen.discrete.design.design_firmware`); for ``q31`` also
   the fixed-point realisation (:func:`codegen.discrete.fixedpoint.design_fixed`);
2. render (:func:`codegen.c.float32.render` / :func:`codegen.c.q31.render_fixed`)
   into a stage directory beside ``out`` (:mod:`codegen.c.output`);
3. build the host shared library (gcc) and, when installed, the Cortex-M7 object;
4. verify on the caller's cases (``cases(design)`` -> ``[(name, SI inputs)]``):
   float32: C bit-identical to the float32 reference, float32 within
   :data:`~codegen.c.build.ACCURACY_LIMIT` of each threshold of float64;
   q31: C bit-identical to the bit-true model, q31 within the limit of float64,
   no value saturated or beyond its bound; then the caller's ``check``;
5. write the report, and only then replace ``out``: any failure leaves it untouched.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from codegen.c.build import ACCURACY_LIMIT, FirmwareError, build_host, build_m7, config_name
from codegen.c.common import write
from codegen.c.float32 import render, signal_units
from codegen.c.output import staged_output
from codegen.c.q31 import render_fixed
from codegen.discrete.coefficients import stable
from codegen.discrete.design import design_firmware
from codegen.discrete.discretize import rounding_report
from codegen.discrete.fixedpoint import design_fixed, observed_headroom
from sim_harness.verify.device import FirmwareLibrary
from sim_harness.verify.equivalence import compare
from sim_harness.verify.fixed_equivalence import compare_fixed
from sim_harness.verify.fixed_reference import FixedLibrary

ARITHMETICS = ("float32", "q31")


@dataclass
class Summary:
    """What a float32 generation built and measured."""

    design: object
    files: dict
    out: Path
    m7_size: dict | None
    state_size_m7: int | None
    cases: list = field(default_factory=list)
    checked: dict = field(default_factory=dict)   # the caller's check's report variables

    @property
    def bit_exact(self):
        return all(c.bit_exact for c in self.cases)

    @property
    def worst_f32_f64(self):
        return max((c.worst_f32_f64 for c in self.cases), default=0.0)


@dataclass
class FixedSummary:
    """What a q31 generation built and measured (``observed``: largest |value|
    per section over the cases, as a fraction of its worst-case bound)."""

    fixed: object
    files: dict
    out: Path
    m7_size: dict | None
    state_size_m7: int | None
    cases: list = field(default_factory=list)
    observed: dict = field(default_factory=dict)
    checked: dict = field(default_factory=dict)

    @property
    def design(self):
        return self.fixed.design

    @property
    def bit_exact(self):
        return all(c.bit_exact for c in self.cases)

    @property
    def worst(self):
        return max((c.worst for c in self.cases), default=0.0)


def generate(config, banks, out, *, cases, arith="float32", settings=None, raw_inputs=(), app_files=None,
             tool="generate-firmware", check=None, log=print):
    """Design, render, build, verify, then replace ``out`` (see the module
    docstring); returns a :class:`Summary` or :class:`FixedSummary`.

    ``banks``: ``{axis: {bank: FDIBank}}``; ``settings``/``raw_inputs``: as
    :func:`~codegen.discrete.design.design_firmware`; ``app_files``: the
    application's own files (float32; :func:`codegen.c.float32.render`);
    ``tool``: the command the files name;
    ``check(summary, case_inputs)``: extra verification after the equivalence,
    returns report variables or raises :class:`~codegen.c.build.FirmwareError`."""
    if arith not in ARITHMETICS:
        raise FirmwareError(f"--arith {arith}: not generated; choose one of {list(ARITHMETICS)} "
                            "(q15: docs/fixedpoint.md)")
    design = design_firmware(config, banks=banks, settings=settings, raw_inputs=raw_inputs)
    check_poles(design)
    units = signal_units(banks)
    cfg_name = config_name(config)
    if arith == "q31":
        fixed = design_fixed(design, config)
        files = render_fixed(fixed, cfg_name, units, tool=tool)
    else:
        files = render(design, cfg_name, units, app_files=app_files, tool=tool)
    prefix = next(n for n in files if n.endswith(".c") and not n.endswith(("_replay.c", "_update.c")))[:-2]
    with staged_output(out, tool) as tmp:
        write(files, tmp)
        log(f"rendered {len(files)} files; building")
        lib = build_host(tmp, prefix)
        m7, state = build_m7(tmp, prefix)
        inputs = cases(design)
        if arith == "q31":
            summary = FixedSummary(fixed, files, Path(out).resolve(), m7, state)
            log("equivalence check: q31 C vs bit-true model vs float64 and float32 on simulated runs")
            _verify_fixed(summary, FixedLibrary(lib, fixed, prefix), inputs)
        else:
            summary = Summary(design, files, Path(out).resolve(), m7, state)
            log("equivalence check: C vs float32 reference vs float64 on simulated runs")
            _verify_float32(summary, FirmwareLibrary(lib, design, prefix), inputs)
        if check is not None:
            summary.checked = check(summary, inputs) or {}
        if arith == "q31":
            files = render_fixed(fixed, cfg_name, units, report=dict(_fixed_report_vars(summary), **summary.checked),
                                 tool=tool)
        else:
            files = render(design, cfg_name, units, report=dict(_report_vars(summary), **summary.checked),
                           app_files=app_files, tool=tool)
        (tmp / "report.md").write_text(files["report.md"])
        summary.files = files
    return summary


def _sections(ax):
    return [s for b in ax.banks for s in b.sections] + [x.section for x in ax.chain.derived if x.role != "map"]


def check_poles(design):
    """Every filter's float32 poles lie strictly inside the unit circle (Jury
    test in double on the coefficients the C holds): a pole on it (a residual
    pole at s = -1e-12 rad/s rounds to z = 1) is marginally stable, so a
    constant input ramps without bound; the on-target update refuses such a
    record too (|z| >= ``POLE_RADIUS``)."""
    for ax in design.axes:
        for sec in _sections(ax):
            a1, a2 = (float(v) for v in sec.float32()[1])
            if not stable(a1, a2, radius=1.0):
                radius = max(abs(np.roots([1.0, -a1, -a2])))
                raise FirmwareError(
                    f"{ax.name}.{sec.name}: a float32 pole at |z| = {radius:.9g} (a1 = {a1!r}, a2 = {a2!r}) is not "
                    "inside the unit circle: the filter is marginally stable or unstable, a constant input ramps "
                    f"without bound; it is too stiff for float32 at {1 / design.sample_time:g} Hz"
                    + _rate_advice(sec, design.sample_time))


#: spacing of float32 numbers just below 1 (2^-24); a section with a pole or
#: zero ``d`` from z = 1 rounds its DC gain by a few times this over ``d``, and
#: the suggested rate keeps that under a sixteenth of the 1 % accuracy limit
FLOAT32_RESOLUTION = 2.0**-24


def _slowest_root(section, Ts):
    """Smallest ``|ln z| / Ts`` (rad/s) over the poles and zeros of ``section``
    (float64; the Tustin zeros at z = -1 aside): how close to z = 1 its
    slowest dynamics sit."""
    b, a = np.array(section.b, float), np.array(section.a, float)
    roots = [np.roots(np.trim_zeros(c, "f")) for c in list(b) + [np.array([1.0, -a[0], -a[1]])] if np.any(c)]
    rates = [abs(np.log(complex(z))) / Ts for r in roots for z in r if abs(z) > 0 and abs(z + 1) > 1e-6]
    return min(rates, default=0.0)


def _rate_advice(section, Ts):
    """``"(its slowest pole or zero ...); give --rate at most X Hz ..."``: the
    rate at which ``section``'s slowest dynamics sit far enough from z = 1."""
    slow = _slowest_root(section, Ts)
    if not slow > 0:
        return (" (a pole or zero so slow that even float64 puts it on z = 1); give --poles (faster filter poles) "
                "or a model without that slow mode")
    return (f" (its slowest pole or zero, {slow:.3g} rad/s, sits {slow * Ts:.2g} from z = 1, where float32 "
            f"resolves 6e-8); give --rate at most {_nice_down(slow * ACCURACY_LIMIT / (16 * FLOAT32_RESOLUTION)):g} "
            "Hz if the model's faster dynamics allow it, or --poles (faster filter poles)")


def _nice_down(x):
    """Largest 1-2-5 x 10^k <= x."""
    k = np.floor(np.log10(x)) if x > 0 else 0
    return float(max((m * 10**k for m in (1, 2, 5) if m * 10**k <= x * (1 + 1e-12)), default=10**k))


def check_rounding(design, samples):
    """A filter whose float32 coefficients move a term's DC gain by more than
    :data:`~codegen.c.build.ACCURACY_LIMIT` and that does not settle within the
    shortest verification run (``samples``; 5 time constants of its slowest
    pole) is refused: the runs cannot show what float32 does to it (a stiff
    filter whose poles crowd z = 1). Filters that settle are judged by the
    runs themselves."""
    Ts = design.sample_time
    with np.errstate(divide="ignore", invalid="ignore"):
        for ax in design.axes:
            for sec in _sections(ax):
                rep = rounding_report(sec, Ts)
                radius = max((abs(p) for p in rep.poles), default=0.0)
                tau = -Ts / np.log(radius) if 0 < radius < 1 else (np.inf if radius >= 1 else 0.0)
                rel = [v for v in rep.dc_gain_rel.values() if np.isfinite(v)]
                if rel and max(rel) > ACCURACY_LIMIT and 5 * tau > samples * Ts:
                    raise FirmwareError(
                        f"{ax.name}.{sec.name}: float32 coefficients change a term's DC gain by {100 * max(rel):.3g} % "
                        f"and its slowest pole (time constant {tau:.3g} s) does not settle within the {samples * Ts:g} s "
                        f"verification runs: the filter is too stiff for float32 at {1 / Ts:g} Hz"
                        + _rate_advice(sec, Ts))


def _verify_float32(summary, library, inputs):
    check_rounding(summary.design, min((x.shape[0] for _, x in inputs), default=0))
    summary.cases = [compare(summary.design, library, x, name) for name, x in inputs]
    bad = [c.name for c in summary.cases if not c.bit_exact]
    if bad:
        raise FirmwareError(f"C and float32 reference differ on {bad} "
                            f"(first sample {[c.first_mismatch for c in summary.cases if not c.bit_exact]})")
    if summary.worst_f32_f64 >= ACCURACY_LIMIT:
        case = max(summary.cases, key=lambda c: c.worst_f32_f64)
        res = max(case.f32_f64, key=case.f32_f64.get)
        raise FirmwareError(f"float32 vs float64 residual difference {100 * summary.worst_f32_f64:.3g} % "
                            f"of a threshold exceeds {100 * ACCURACY_LIMIT:g} % ({res}, run {case.name!r}): "
                            "that threshold is too small for float32 arithmetic")


def _verify_fixed(summary, library, inputs):
    summary.cases = [compare_fixed(summary.fixed, library, x, name) for name, x in inputs]
    summary.observed = observed_headroom(summary.fixed, [c.run for c in summary.cases])
    bad = [c.name for c in summary.cases if not c.bit_exact]
    if bad:
        raise FirmwareError(f"q31 C and bit-true model differ on {bad}")
    if summary.worst >= ACCURACY_LIMIT:
        raise FirmwareError(f"q31 vs float64 residual difference {100 * summary.worst:.3g} % of a threshold "
                            f"exceeds {100 * ACCURACY_LIMIT:g} %")
    over = {k: v for k, v in summary.observed.items() if v > 1}
    if over or any(c.rail_hits for c in summary.cases):
        raise FirmwareError(f"signals beyond their worst-case bound {over} or saturated in simulation")


def _report_vars(summary):
    d = summary.design

    def rounding_row(name, section):
        rep = rounding_report(section, d.sample_time)
        dc = max((v for v in rep.dc_gain_rel.values() if v == v), default=0.0)
        return {"name": name, "pole_dz": f"{rep.pole_dz:.2g}", "pole_ds": f"{rep.pole_ds:.2g}",
                "zero_dz": f"{max(rep.zero_dz.values()):.2g}", "dc": f"{dc:.2g}"}

    rounding = []
    for ax in d.axes:
        rounding += [rounding_row(f"{ax.name}.{sec.name}", sec) for b in ax.banks for sec in b.sections]
        rounding += [rounding_row(f"{ax.name}.{x.name}", x.section) for x in ax.chain.derived if x.role != "map"]
    cases = [{"name": c.name, "samples": c.samples, "bit_exact": "yes" if c.bit_exact else "NO",
              "worst": f"{100 * c.worst_f32_f64:.2g}",
              "events": "; ".join(f"{k}: " + ", ".join(f"{lab} @{t:g} s" for t, lab in ev)
                                  for k, ev in c.events.items() if len(ev) > 2)}
             for c in summary.cases]
    per_res = {}
    for c in summary.cases:
        for k, v in c.f32_f64.items():
            per_res[k] = max(per_res.get(k, 0.0), v)
    return {"rounding": rounding, "cases": cases,
            "per_residual": [{"name": k, "pct": f"{100 * v:.2g}"} for k, v in per_res.items()],
            "m7": summary.m7_size, "m7_state": summary.state_size_m7,
            "limit_pct": f"{100 * ACCURACY_LIMIT:g}",
            "thresholds": [{"name": f"{ax.name}.{s.name}", "threshold": f"{lim.threshold:g}",
                            "persistence": lim.persistence, "order": o,
                            "route": ", ".join(ax.chain.routes[s.name])}
                           for ax in d.axes for b in ax.banks
                           for s, lim, o in zip(b.sections, b.limits, b.orders)],
            "tables": [{"name": f"{b.name}", "residuals": b.logic.residuals,
                        "rows": [{"fault": f, "must": [int(m >> i & 1) for i in range(len(b.logic.residuals))]}
                                 for f, m in zip(b.logic.faults, b.logic.must)]}
                       for b in d.axes[0].banks]}


def _fixed_report_vars(s):
    return {"cases": [{"name": c.name, "samples": c.samples, "bit_exact": "yes" if c.bit_exact else "NO",
                       "worst": f"{100 * c.worst:.2g}", "diff": c.decision_diff, "rails": c.rail_hits}
                      for c in s.cases],
            "observed": [{"name": k, "pct": f"{100 * v:.3g}"} for k, v in s.observed.items()],
            "m7": s.m7_size, "m7_state": s.state_size_m7, "limit_pct": f"{100 * ACCURACY_LIMIT:g}"}
