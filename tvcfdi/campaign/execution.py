"""One campaign run: the firmware it is evaluated with, the bench twin's
readings, the C's outputs, the metrics (:func:`execute`, a Dask task).

What flies is what is measured: the firmware is generated from the
configuration by the same pipeline as ``generate-firmware`` (bit-exact
check included) and each run's 1 kHz readings go through its host shared
library (float32 or q31).
"""
from __future__ import annotations

import hashlib
import inspect
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from codegen.apps.fly_safe import fly_safe_design
from tvcfdi.campaign.metrics import bank_views, evaluate_run
from tvcfdi.campaign.detectability import operating_point
from tvcfdi.backends import backend
from tvcfdi.bench import Bench, load_bench
from tvcfdi.fly_safe_firmware import generate_fly_safe as generate
from sim_harness.sim.config import DEFAULT_CONFIG
from sim_harness.sim.profiles import EXPERIMENTS
from sim_harness.sim.simulator import simulate
from sim_harness.verify.reference import firmware_inputs


@dataclass(frozen=True)
class Firmware:
    """The generated firmware a campaign evaluates with (plain, picklable)."""

    library: str            # path of lib<prefix>.so
    prefix: str
    arith: str
    design: object          # codegen.discrete.design.FirmwareDesign
    realisation: object     # the backend's realisation of it (tvcfdi.backends)

    @property
    def digest(self):
        return self.design.digest


def metrics_digest():
    """sha256 of the code that turns a run into a stored row (execution, metrics
    and what they call): rows stored by other code are not mixed with new ones on resume."""
    h = hashlib.sha256()
    for name in ("execution.py", "metrics.py", "counters.py", "detectability.py", "store.py"):
        h.update((Path(__file__).parent / name).read_bytes())
    return h.hexdigest()


def config_digest(bench):
    """sha256 of the configuration file's bytes (``bench``: a
    :class:`~tvcfdi.bench.Bench` or its path; None: the built-in one)."""
    path = bench.path if isinstance(bench, Bench) else Path(bench or DEFAULT_CONFIG)
    return hashlib.sha256(path.read_bytes()).hexdigest()


def design_firmware_for(bench, arith, out):
    """The :class:`Firmware` of ``bench`` (a :class:`~tvcfdi.bench.Bench` or
    its path) to be built into ``out`` (design only)."""
    bench = load_bench(bench)
    design, realisation = _design(bench, arith)
    prefix = f"fdi_{design.name}{backend(arith).suffix}"
    return Firmware(str(Path(out) / "build" / f"lib{prefix}.so"), prefix, arith, design, realisation)


_DESIGNS = {}


def _design(bench, arith):
    """The discrete design (and q31 realisation) of a bench, once per file content
    and arithmetic in a process."""
    key = (config_digest(bench), arith)
    if key not in _DESIGNS:
        design = fly_safe_design(bench.config)
        _DESIGNS[key] = design, backend(arith).realise(design, bench.config)
        if len(_DESIGNS) > 8:
            _DESIGNS.pop(next(iter(_DESIGNS)))
    return _DESIGNS[key]


def build_firmware(fw, bench, log=print):
    """Generate, build and verify ``fw`` (the generate-firmware pipeline, bit-exact
    check included) unless its library is already there with the same digest;
    ``bench``: a :class:`~tvcfdi.bench.Bench` or its path."""
    try:
        evaluator(fw)
        return
    except (OSError, RuntimeError):
        pass
    out = Path(fw.library).parent.parent
    log(f"generating the {fw.arith} firmware into {out}")
    generate(load_bench(bench), out, log=lambda m: None, arith=fw.arith)
    _EVALUATORS.pop(fw.library, None)
    evaluator(fw)


_EVALUATORS = {}


def evaluator(fw):
    """``inputs (n, n_raw) SI -> (residuals SI, status, thresholds)`` through the
    library (cached per process); ``thresholds``: per residual column the one the
    C compared with, in residual units: the design's number for a fixed one, the
    ``(n,)`` trace the C's batch returned for an adaptive one (None when every
    threshold is fixed)."""
    ev = _EVALUATORS.get(fw.library)
    if ev is not None:
        return ev
    if not Path(fw.library).exists():
        raise FileNotFoundError(fw.library)
    limits = [lim for ax in fw.design.axes for b in ax.banks for lim in b.limits]
    adaptive = any(lim.adaptive is not None for lim in limits)

    def columns(traces, scales):
        """The thresholds per column in residual units: fixed ones as the number
        the C compared with, adaptive ones as float64 traces."""
        if traces.shape[0] == 0:
            return [float(lim.threshold) for lim in limits]
        return [np.asarray(traces[:, j], np.float64) * s if lim.adaptive is not None else float(traces[0, j]) * s
                for j, (lim, s) in enumerate(zip(limits, scales))]

    arith = backend(fw.arith)
    lib = arith.library(fw.library, fw.realisation, fw.prefix)

    def ev(x):
        residuals, status, traces, scales = arith.batch(lib, fw.realisation, x, adaptive)
        return residuals, status, columns(traces, scales) if adaptive else None
    _EVALUATORS[fw.library] = ev
    return ev


def profile_params(case, seed):
    """The case's profile parameters; a seeded generator (mission) gets the run's seed
    unless the case fixes one, so seeds vary the profile too."""
    params = dict(case.profile)
    exp = EXPERIMENTS.get(case.experiment)
    if exp is not None and "seed" in inspect.signature(exp.generator).parameters and "seed" not in params:
        params["seed"] = seed
    return params


def simulate_run(case, seed, twin):
    """The bench twin's log of one run (deterministic in ``seed``); ``twin``:
    the twin's configuration (a loaded :class:`sim_harness.sim.config.Config`,
    as :func:`tvcfdi.campaign.runner.run_campaign` passes it, or a path)."""
    return simulate(twin, experiment=case.experiment, scenario=case.scenario, seed=seed,
                    duration=case.duration_s, progress=False, overrides=case.overrides or None,
                    profile_params=profile_params(case, seed), axes=case.axes)


def run_inputs(case, seed, fw, twin):
    """The firmware's ``(n, n_raw)`` SI inputs of one run: the bench twin
    simulated, read as the firmware reads it."""
    return firmware_inputs(fw.design, simulate_run(case, seed, twin))


def execute(case, seed, fw, twin, detect_window_s, recovery_s, candidates=None, edges=None):
    """One run: simulate (``twin``: the twin's configuration, see
    :func:`simulate_run`), evaluate through the C, measure; a store row (errors
    recorded). ``edges``: the detectability map's bins."""
    row = {"case": case.name, "seed": int(seed), "ok": False, "error": None, "duration_s": case.duration_s,
           "fault_free_s": 0.0, "inhibited_s": 0.0, "false_alarms": [], "faults": [], "peaks": [],
           "levels": [], "roc_false_alarms": [],
           "timing": {"simulate_s": 0.0, "evaluate_s": 0.0, "metrics_s": 0.0}}
    try:
        t0 = time.perf_counter()
        log = simulate_run(case, seed, twin)
        x = firmware_inputs(fw.design, log)
        t1 = time.perf_counter()
        residuals, status, thresholds = evaluator(fw)(x)
        t2 = time.perf_counter()
        m = evaluate_run(bank_views(fw.design), residuals, status, case.scenario.faults,
                         fw.design.sample_time, fw.design.settings.settle_samples,
                         detect_window_s, recovery_s, candidates, thresholds,
                         operating_point(log, [a.name for a in fw.design.axes]), edges)
        t3 = time.perf_counter()
        row.update(m, ok=True, timing={"simulate_s": t1 - t0, "evaluate_s": t2 - t1, "metrics_s": t3 - t2})
    except Exception as exc:  # recorded with the run; the campaign goes on
        last = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
        where = f" ({Path(last.filename).name}:{last.lineno})" if last else ""
        row["error"] = f"{type(exc).__name__}: {exc}{where}"
    return row
