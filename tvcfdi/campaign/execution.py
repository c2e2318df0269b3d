"""One campaign run: the firmware it is evaluated with, the bench twin's
readings, the C's outputs, the metrics (:func:`execute`, a Dask task).

What flies is what is measured: the firmware is generated from the
configuration by the same pipeline as ``generate-firmware`` (bit-exact
check included) and each run's 1 kHz readings go through its host shared
library (float32 or q31).
"""
from __future__ import annotations

import functools
import hashlib
import inspect
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from codegen.apps.fly_safe import fly_safe_design
from tvcfdi.campaign.metrics import bank_views, evaluate_run
from codegen.config import load_config
from codegen.discrete.qformats import design_fixed
from tvcfdi.fly_safe_firmware import generate_fly_safe as generate
from sim_harness.sim.config import DEFAULT_CONFIG
from sim_harness.sim.profiles import EXPERIMENTS
from sim_harness.sim.simulator import simulate
from sim_harness.verify.device import FirmwareLibrary
from sim_harness.verify.fixed_reference import FixedLibrary, fixed_threshold_traces
from sim_harness.verify.reference import firmware_inputs, threshold_traces


@dataclass(frozen=True)
class Firmware:
    """The generated firmware a campaign evaluates with (plain, picklable)."""

    library: str            # path of lib<prefix>.so
    prefix: str
    arith: str
    design: object          # codegen.discrete.design.FirmwareDesign
    fixed: object = None    # codegen.discrete.qformats.FixedDesign for q31

    @property
    def digest(self):
        return self.design.digest


def metrics_digest():
    """sha256 of the code that turns a run into a stored row (execution and metrics):
    rows stored by other code are not mixed with new ones on resume."""
    h = hashlib.sha256()
    for name in ("execution.py", "metrics.py", "store.py"):
        h.update((Path(__file__).parent / name).read_bytes())
    return h.hexdigest()


def config_digest(config_path):
    """sha256 of the configuration file's bytes (the built-in one when None)."""
    return hashlib.sha256(Path(config_path or DEFAULT_CONFIG).read_bytes()).hexdigest()


def design_firmware_for(config_path, arith, out):
    """The :class:`Firmware` of ``config_path`` to be built into ``out`` (design only)."""
    design, fixed = _design(config_digest(config_path), config_path, arith)
    prefix = f"fdi_{design.name}" + ("_q31" if arith == "q31" else "")
    return Firmware(str(Path(out) / "build" / f"lib{prefix}.so"), prefix, arith, design, fixed)


@functools.lru_cache(maxsize=8)
def _design(digest, config_path, arith):
    """The discrete design (and q31 realisation) of a configuration, once per content."""
    config = load_config(config_path)
    design = fly_safe_design(config)
    fixed = None
    if arith == "q31":
        fixed = design_fixed(design, config)
    return design, fixed


def build_firmware(fw, config_path, log=print):
    """Generate, build and verify ``fw`` (the generate-firmware pipeline, bit-exact
    check included) unless its library is already there with the same digest."""
    try:
        evaluator(fw)
        return
    except (OSError, RuntimeError):
        pass
    out = Path(fw.library).parent.parent
    log(f"generating the {fw.arith} firmware into {out}")
    generate(config_path, out, log=lambda m: None, arith=fw.arith)
    _EVALUATORS.pop(fw.library, None)
    evaluator(fw)


_EVALUATORS = {}


def evaluator(fw):
    """``inputs (n, n_raw) SI -> (residuals SI, status, thresholds)`` through the
    library (cached per process); ``thresholds``: per residual column the one the
    C compared with, in residual units (an ``(n,)`` trace for an adaptive one,
    from the C's own chain signals by the bit-exact reference), or None when
    every threshold is fixed."""
    ev = _EVALUATORS.get(fw.library)
    if ev is not None:
        return ev
    if not Path(fw.library).exists():
        raise FileNotFoundError(fw.library)
    adaptive = any(lim.adaptive is not None for ax in fw.design.axes for b in ax.banks for lim in b.limits)
    if fw.arith == "q31":
        lib = FixedLibrary(fw.library, fw.fixed, fw.prefix)
        scales = np.tile(fw.fixed.residual_scales(), len(fw.fixed.axes))

        def ev(x):
            run = lib.run(fw.fixed.codes(x))
            thr = None
            if adaptive:
                thr = [np.asarray(t, np.float64) * s
                       for t, s in zip(fixed_threshold_traces(fw.fixed, run.signals), scales)]
            return run.residuals_si(fw.fixed), run.status, thr
    else:
        lib = FirmwareLibrary(fw.library, fw.design, fw.prefix)

        def ev(x):
            run = lib.run(x, signals=adaptive)
            return run.residuals, run.status, threshold_traces(fw.design, run.signals) if adaptive else None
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


def run_inputs(case, seed, fw, config_path):
    """The firmware's ``(n, n_raw)`` SI inputs of one run: the bench twin
    simulated (deterministic in ``seed``), read as the firmware reads it."""
    log = simulate(config_path, experiment=case.experiment, scenario=case.scenario, seed=seed,
                   duration=case.duration_s, progress=False, overrides=case.overrides or None,
                   profile_params=profile_params(case, seed), axes=case.axes)
    return firmware_inputs(fw.design, log)


def execute(case, seed, fw, config_path, detect_window_s, recovery_s, candidates=None):
    """One run: simulate, evaluate through the C, measure; a store row (errors recorded)."""
    row = {"case": case.name, "seed": int(seed), "ok": False, "error": None, "duration_s": case.duration_s,
           "fault_free_s": 0.0, "inhibited_s": 0.0, "false_alarms": [], "faults": [], "peaks": [],
           "levels": [], "timing": {"simulate_s": 0.0, "evaluate_s": 0.0, "metrics_s": 0.0}}
    try:
        t0 = time.perf_counter()
        x = run_inputs(case, seed, fw, config_path)
        t1 = time.perf_counter()
        residuals, status, thresholds = evaluator(fw)(x)
        t2 = time.perf_counter()
        m = evaluate_run(bank_views(fw.design), residuals, status, case.scenario.faults,
                         fw.design.sample_time, fw.design.settings.settle_samples,
                         detect_window_s, recovery_s, candidates, thresholds)
        t3 = time.perf_counter()
        row.update(m, ok=True, timing={"simulate_s": t1 - t0, "evaluate_s": t2 - t1, "metrics_s": t3 - t2})
    except Exception as exc:  # recorded with the run; the campaign goes on
        last = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
        where = f" ({Path(last.filename).name}:{last.lineno})" if last else ""
        row["error"] = f"{type(exc).__name__}: {exc}{where}"
    return row
