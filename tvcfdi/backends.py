"""The arithmetic backends of the generated C: one interface, two implementations.

A backend takes a discrete design (:class:`~codegen.discrete.design.FirmwareDesign`)
to a *realisation* (the design itself in float32, the Q31 formats and
mantissas of :func:`~codegen.discrete.qformats.design_fixed` in q31), renders
it to C, loads the host library built from it, and verifies one case:

==================  ==============================  =====================================
step                float32                          q31
==================  ==============================  =====================================
``realise``         the design                       :func:`codegen.discrete.qformats.design_fixed`
``render``          :func:`codegen.c.float32.render` :func:`codegen.c.q31.render_fixed`
``library``         :class:`~sim_harness.verify.device.FirmwareLibrary`
                                                     :class:`~sim_harness.verify.fixed_reference.FixedLibrary`
``compare``         C == float32 reference, vs f64   C == bit-true model, vs f64, vs f32 decisions
``accept``          worst vs f64 < the limit, and    the same, and no value beyond its
                    a stiff filter is refused        worst-case bound or saturated
``batch``           SI inputs -> the C's residuals,  codes in, residuals back in SI; the
                    status, threshold traces         traces' scale per residual
==================  ==============================  =====================================

The generation pipeline (:mod:`tvcfdi.pipeline`) and the campaign call these
and never branch on the arithmetic; :data:`BACKENDS` maps a name to its backend.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from codegen.c.build_rules import ACCURACY_LIMIT
from codegen.c.build import FirmwareError
from codegen.c.float32 import render
from codegen.c.q31 import render_fixed
from codegen.discrete.coefficients import stable
from codegen.discrete.discretize import rounding_report
from codegen.discrete.qformats import design_fixed, observed_headroom, section_table
from sim_harness.verify.device import FirmwareLibrary
from sim_harness.verify.equivalence import compare
from sim_harness.verify.fixed_equivalence import compare_fixed
from sim_harness.verify.fixed_reference import FixedLibrary


@dataclass
class Summary:
    """What one generation built and measured: the backend, its realisation
    of the design, the files, the Cortex-M7 sizes, the verification cases
    (each with ``bit_exact``, ``worst``: the largest |r - r_f64| / threshold,
    and ``run``: the reference run), ``observed`` (q31: largest |value| per
    section as a fraction of its worst-case bound) and the caller's check."""

    backend: "Backend"
    realisation: object
    files: dict
    out: Path
    m7_size: dict | None
    state_size_m7: int | None
    cases: list = field(default_factory=list)
    observed: dict = field(default_factory=dict)
    checked: dict = field(default_factory=dict)

    @property
    def design(self):
        return self.backend.design_of(self.realisation)

    @property
    def bit_exact(self):
        return all(c.bit_exact for c in self.cases)

    @property
    def worst(self):
        return max((c.worst for c in self.cases), default=0.0)


class Backend:
    """The interface; see the module docstring. ``name``: the ``--arith``
    value; ``suffix``: what the C prefix gets (``fdi_<name><suffix>``)."""

    name = ""
    suffix = ""

    def realise(self, design, config):
        raise NotImplementedError

    def design_of(self, realisation):
        raise NotImplementedError

    def render(self, realisation, config_file, units, *, tool, report=None, app_files=None):
        raise NotImplementedError

    def library(self, path, realisation, prefix):
        raise NotImplementedError

    def compare(self, realisation, library, inputs, name):
        raise NotImplementedError

    def accept(self, summary, inputs):
        """Raise :class:`~codegen.c.build.FirmwareError` unless the cases pass."""
        bad = [c.name for c in summary.cases if not c.bit_exact]
        if bad:
            raise FirmwareError(f"{self.name} C and its reference differ on {bad} "
                                f"(first sample {[c.first_mismatch for c in summary.cases if not c.bit_exact]})")
        if summary.worst >= ACCURACY_LIMIT:
            case = max(summary.cases, key=lambda c: c.worst)
            res = max(case.vs_float64, key=case.vs_float64.get)
            raise FirmwareError(f"{self.name} vs float64 residual difference {100 * summary.worst:.3g} % of a "
                                f"threshold exceeds {100 * ACCURACY_LIMIT:g} % ({res}, run {case.name!r}): "
                                f"that threshold is too small for {self.name} arithmetic")

    def batch(self, library, realisation, x, thresholds):
        """One run of ``(n, n_raw)`` SI inputs through the loaded ``library``:
        ``(residuals SI, status words, threshold traces, scale per residual
        column)``; the traces (the thresholds the C compared with, only when
        ``thresholds``) times the scale are in residual units."""
        raise NotImplementedError

    def report_vars(self, summary):
        """Template variables of ``report.md`` from the verification."""
        raise NotImplementedError

    def summary_lines(self, summary):
        """The CLI's lines about the realisation and the cases."""
        raise NotImplementedError


class Float32(Backend):
    name, suffix = "float32", ""

    def realise(self, design, config):
        return design

    def design_of(self, realisation):
        return realisation

    def render(self, realisation, config_file, units, *, tool, report=None, app_files=None):
        return render(realisation, config_file, units, report=report, app_files=app_files, tool=tool)

    def library(self, path, realisation, prefix):
        return FirmwareLibrary(path, realisation, prefix)

    def compare(self, realisation, library, inputs, name):
        return compare(realisation, library, inputs, name)

    def batch(self, library, realisation, x, thresholds):
        run = library.run(x, signals=False, thresholds=thresholds)
        scales = np.ones(sum(len(b.limits) for ax in realisation.axes for b in ax.banks))
        return run.residuals, run.status, run.thresholds, scales

    def accept(self, summary, inputs):
        check_rounding(summary.design, min((x.shape[0] for _, x in inputs), default=0))
        super().accept(summary, inputs)

    def report_vars(self, summary):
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
                  "worst": f"{100 * c.worst:.2g}",
                  "events": "; ".join(f"{k}: " + ", ".join(f"{lab} @{t:g} s" for t, lab in ev)
                                      for k, ev in c.events.items() if len(ev) > 2)}
                 for c in summary.cases]
        per_res = {}
        for c in summary.cases:
            for k, v in c.vs_float64.items():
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

    def summary_lines(self, summary):
        return [f"  {c.name:<32} {c.samples:>7} samples  bit-exact {'yes' if c.bit_exact else 'NO '}  "
                f"float32 vs float64 max {100 * c.worst:.2g} % of threshold" for c in summary.cases] + [
            f"  equivalence: {'PASS' if summary.bit_exact else 'FAIL'}; worst float32 vs float64 "
            f"{100 * summary.worst:.2g} % of a threshold (limit {100 * ACCURACY_LIMIT:g} %)"]


class Q31(Backend):
    name, suffix = "q31", "_q31"

    def realise(self, design, config):
        return design_fixed(design, config)

    def design_of(self, realisation):
        return realisation.design

    def render(self, realisation, config_file, units, *, tool, report=None, app_files=None):
        return render_fixed(realisation, config_file, units, report=report, tool=tool)

    def library(self, path, realisation, prefix):
        return FixedLibrary(path, realisation, prefix)

    def compare(self, realisation, library, inputs, name):
        return compare_fixed(realisation, library, inputs, name)

    def batch(self, library, realisation, x, thresholds):
        run = library.run(realisation.codes(x), thresholds=thresholds)
        scales = np.tile(realisation.residual_scales(), len(realisation.axes))
        return run.residuals_si(realisation), run.status, run.thresholds, scales

    def accept(self, summary, inputs):
        summary.observed = observed_headroom(summary.realisation, [c.run for c in summary.cases])
        super().accept(summary, inputs)
        over = {k: v for k, v in summary.observed.items() if v > 1}
        if over or any(c.rail_hits for c in summary.cases):
            raise FirmwareError(f"signals beyond their worst-case bound {over} or saturated in simulation")

    def report_vars(self, summary):
        return {"cases": [{"name": c.name, "samples": c.samples, "bit_exact": "yes" if c.bit_exact else "NO",
                           "worst": f"{100 * c.worst:.2g}", "diff": c.decision_diff, "rails": c.rail_hits}
                          for c in summary.cases],
                "observed": [{"name": k, "pct": f"{100 * v:.3g}"} for k, v in summary.observed.items()],
                "m7": summary.m7_size, "m7_state": summary.state_size_m7,
                "limit_pct": f"{100 * ACCURACY_LIMIT:g}"}

    def summary_lines(self, summary):
        fixed = summary.realisation
        lines = [f"  rounding {fixed.settings.rounding}",
                 "  section                 Q (LSB 2^-f)  post kernel  |p|      ||1/A||1 headroom dB  coef err  "
                 "noise rms (SI)"]
        for r in section_table(fixed):
            lines.append(f"  {r['name']:<23} f={r['q'][2:]:<10} {r['postshift']:>4} {r['kernel']:<6} "
                         f"{r['radius']:<8} {r['gain']:>8} {r['headroom']:>11} {r['coef']:>9}  {r['noise']}")
        lines += [f"  {c.name:<32} {c.samples:>7} samples  bit-exact {'yes' if c.bit_exact else 'NO '}  "
                  f"q31 vs float64 max {100 * c.worst:.2g} % of threshold  decisions != float32: "
                  f"{c.decision_diff}  saturated: {c.rail_hits}" for c in summary.cases]
        worst_obs = max(summary.observed.values(), default=0.0)
        lines.append(f"  equivalence: {'PASS' if summary.bit_exact else 'FAIL'}; worst q31 vs float64 "
                     f"{100 * summary.worst:.2g} % of a threshold (limit {100 * ACCURACY_LIMIT:g} %); largest "
                     f"observed |value| {100 * worst_obs:.3g} % of its worst-case bound")
        return lines


#: the backends by ``--arith`` name
BACKENDS = {b.name: b for b in (Float32(), Q31())}


def backend(arith):
    """The backend of ``--arith arith``, or FirmwareError listing the ones there are."""
    try:
        return BACKENDS[arith]
    except KeyError:
        raise FirmwareError(f"--arith {arith}: not generated; choose one of {list(BACKENDS)} "
                            "(q15: docs/fixedpoint.md)") from None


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
    :data:`~codegen.c.build_rules.ACCURACY_LIMIT` and that does not settle within the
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


