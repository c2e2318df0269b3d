"""C-vs-Python equivalence of the generated FDI on simulated bench runs.

Per case (an experiment, fault-free or with a Section 6.3 scenario): the
device library (:mod:`sim_harness.verify.device`) and the float32 reference
(:func:`~sim_harness.verify.reference.run_float32`) must agree bit for bit on
residuals, status words and chain signals; the float32 residuals are
compared with the float64 reference and the largest difference is
reported as a fraction of each residual's threshold.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from codegen.discrete.evaluation import STATE_NAMES, status_field
from sim_harness.sim.simulator import simulate
from sim_harness.verify.reference import firmware_inputs, run_float32, run_float64

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"

#: (case name, experiment, scenario file or None): the three experiments
#: fault-free and the Section 6.3 faults (sine sweep)
DEFAULT_CASES = (
    ("step", "step", None),
    ("sine", "sine", None),
    ("mission", "mission", None),
    ("sine + f1_PS, f2_PS (Fig. 16)", "sine", "ps_unit_then_sensor1.toml"),
    ("sine + i_meas_2 (Fig. 17)", "sine", "ps_second_sensor.toml"),
    ("sine + beta, y_a (Fig. 18)", "sine", "ma_beta_then_ya.toml"),
    ("sine + theta 4 rev (Fig. 19)", "sine", "ma_theta_4rev.toml"),
    ("sine, every axis moving", "sine", None, "all"),
)


@dataclass
class CaseResult:
    """Outcome of one case; ``vs_float64`` maps ``axis.residual`` to
    ``max |r32 - r64| / threshold``; ``events``: :func:`transitions`;
    ``run``: the float32 reference's run."""

    name: str
    samples: int
    residuals_equal: bool
    status_equal: bool
    signals_equal: bool
    first_mismatch: int | None
    vs_float64: dict = field(default_factory=dict)
    events: dict = field(default_factory=dict)
    run: object = None

    @property
    def bit_exact(self):
        return self.residuals_equal and self.status_equal and self.signals_equal

    @property
    def worst(self):
        return max(self.vs_float64.values()) if self.vs_float64 else 0.0


def _same_bits(a, b):
    return np.asarray(a).view(np.uint32) == np.asarray(b).view(np.uint32)


def compare(design, library, inputs, name="case"):
    """Run ``inputs`` (n, n_raw) through the library and both references."""
    dev = library.run(inputs)
    ref = run_float32(design, inputs)
    f64 = run_float64(design, inputs)
    eq_res = _same_bits(dev.residuals, ref.residuals)
    eq_sig = _same_bits(dev.signals, ref.signals)
    eq_sta = dev.status == ref.status
    rows = ~(eq_res.all(axis=1) & eq_sig.all(axis=1) & eq_sta.all(axis=1))
    first = int(np.argmax(rows)) if rows.any() else None
    ratio = {}
    for j, (axis, _, res) in enumerate(design.residuals):
        err = np.abs(ref.residuals[:, j].astype(np.float64) - f64.residuals[:, j])
        ratio[f"{axis}.{res}"] = float(err.max() / design.threshold(axis, res)) if err.size else 0.0
    return CaseResult(name, int(inputs.shape[0]), bool(eq_res.all()), bool(eq_sta.all()), bool(eq_sig.all()),
                      first, ratio, transitions(design, ref.status), ref)


def transitions(design, status, limit=6):
    """``{"axis.bank": [(time s, "state[: fault]"), ...]}``: the first ``limit``
    changes of state or isolated fault of each bank (from the first sample)."""
    Ts = design.sample_time
    faults = {(a.name, b.name): b.logic.faults for a in design.axes for b in a.banks}
    out = {}
    for j, (axis, bank) in enumerate(design.banks):
        state = status_field(status[:, j], "state").astype(np.int64)
        fault = status_field(status[:, j], "fault").astype(np.int64)
        multiple = status_field(status[:, j], "multiple").astype(np.int64)
        key = (state * 16 + fault) * 2 + multiple
        idx = np.flatnonzero(np.diff(key)) + 1 if key.size else np.array([], int)
        idx = np.concatenate([[0], idx]) if key.size else idx
        events = []
        for k in idx[:limit]:
            label = STATE_NAMES[int(state[k])]
            if label == "isolated":
                label += ": " + faults[(axis, bank)][int(fault[k])]
            if multiple[k]:
                label += " (or several faults at once)"
            events.append((round(float(k * Ts), 3), label))
        out[f"{axis}.{bank}"] = events
    return out


def bench_inputs(design, cases=DEFAULT_CASES, seed=0, config=None, duration=None):
    """``[(case name, (n, n_raw) SI readings)]`` of each case simulated on the
    bench twin (``duration`` s overrides the experiments'). A case is
    ``(name, experiment, scenario)``, the experiment moving the first axis, or
    ``(name, experiment, scenario, "all")``: every axis of the design moving
    (what exercises the cross-axis input maps)."""
    out = []
    for name, experiment, scenario, *moving in cases:
        axes = tuple(a.name for a in design.axes) if moving == ["all"] else None
        log = simulate(config, experiment=experiment, scenario=(SCENARIOS / scenario) if scenario else None,
                       seed=seed, duration=duration, progress=False, axes=axes)
        out.append((name, firmware_inputs(design, log)))
    return out


def bench_cases(config=None, cases=None):
    """``cases(design)`` as the generation pipeline takes it: ``cases``
    (default :data:`DEFAULT_CASES`) simulated on the bench twin of ``config`` (the
    twin's :class:`~sim_harness.sim.config.Config`, parsed once by the caller, or its file)."""
    return lambda design: bench_inputs(design, DEFAULT_CASES if cases is None else cases, config=config)


def run_cases(design, library, cases=DEFAULT_CASES, seed=0, config=None, duration=None):
    """:func:`compare` on each simulated case (``duration`` s overrides the experiments')."""
    return [compare(design, library, inputs, name)
            for name, inputs in bench_inputs(design, cases, seed, config, duration)]
