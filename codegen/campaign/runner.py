"""``run_campaign``: every (case, seed) simulated by the bench twin and
evaluated by the generated C, on Dask, stored as it arrives, resumable.

What flies is what is measured: the firmware is generated from the
configuration by the same pipeline as ``generate-firmware`` (bit-exact check
included) into ``DIR/firmware``, and each run's 1 kHz readings go through
its host shared library (float32 or q31). Runs are Dask tasks on a local
cluster (``workers`` processes, one thread each) or on an existing scheduler
(``scheduler="tcp://host:port"``); ``workers=0`` runs them in this process
(for debugging and the benchmark's baseline).
"""
from __future__ import annotations

import functools
import hashlib
import inspect
import logging
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from .metrics import bank_views, evaluate_run
from .spec import Campaign
from .store import ResultStore, write_json
from .summary import summarize

FLUSH_S = 2.0


@dataclass(frozen=True)
class Firmware:
    """The generated firmware a campaign evaluates with (plain, picklable)."""

    library: str            # path of lib<prefix>.so
    prefix: str
    arith: str
    design: object          # codegen.design.FirmwareDesign
    fixed: object = None    # codegen.fixedpoint.FixedDesign for q31

    @property
    def digest(self):
        return self.design.digest


def config_digest(config_path):
    """sha256 of the configuration file's bytes (the built-in one when None)."""
    from sim_harness.config import DEFAULT_CONFIG
    return hashlib.sha256(Path(config_path or DEFAULT_CONFIG).read_bytes()).hexdigest()


def design_firmware_for(config_path, arith, out):
    """The :class:`Firmware` of ``config_path`` to be built into ``out`` (design only)."""
    design, fixed = _design(config_digest(config_path), config_path, arith)
    prefix = f"fdi_{design.name}" + ("_q31" if arith == "q31" else "")
    return Firmware(str(Path(out) / "build" / f"lib{prefix}.so"), prefix, arith, design, fixed)


@functools.lru_cache(maxsize=8)
def _design(digest, config_path, arith):
    """The discrete design (and q31 realisation) of a configuration, once per content."""
    from codegen.config import load_config
    from codegen.design import design_firmware
    from codegen.tvc_models import fly_safe_banks

    config = load_config(config_path)
    design = design_firmware(config, banks=fly_safe_banks(config))
    fixed = None
    if arith == "q31":
        from codegen.fixedpoint import design_fixed
        fixed = design_fixed(design, config)
    return design, fixed


def build_firmware(fw, config_path, log=print):
    """Generate, build and verify ``fw`` (the generate-firmware pipeline, bit-exact
    check included) unless its library is already there with the same digest."""
    try:
        _evaluator(fw)
        return
    except (OSError, RuntimeError):
        pass
    out = Path(fw.library).parent.parent
    log(f"generating the {fw.arith} firmware into {out}")
    if fw.arith == "q31":
        from codegen.firmware_fixed import generate_fixed
        generate_fixed(config_path, out, log=lambda m: None)
    else:
        from codegen.firmware import generate
        generate(config_path, out, log=lambda m: None)
    _EVALUATORS.pop(fw.library, None)
    _evaluator(fw)


_EVALUATORS = {}


def _evaluator(fw):
    """``inputs (n, n_raw) SI -> (residuals SI, status)`` through the library (cached per process)."""
    ev = _EVALUATORS.get(fw.library)
    if ev is not None:
        return ev
    if not Path(fw.library).exists():
        raise FileNotFoundError(fw.library)
    if fw.arith == "q31":
        from sim_harness.fixed_reference import FixedLibrary
        lib = FixedLibrary(fw.library, fw.fixed, fw.prefix)

        def ev(x):
            run = lib.run(fw.fixed.codes(x))
            return run.residuals_si(fw.fixed), run.status
    else:
        from sim_harness.device import FirmwareLibrary
        lib = FirmwareLibrary(fw.library, fw.design, fw.prefix)

        def ev(x):
            run = lib.run(x, signals=False)
            return run.residuals, run.status
    _EVALUATORS[fw.library] = ev
    return ev


def profile_params(case, seed):
    """The case's profile parameters; a seeded generator (mission) gets the run's seed
    unless the case fixes one, so seeds vary the profile too."""
    from sim_harness.profiles import EXPERIMENTS

    params = dict(case.profile)
    exp = EXPERIMENTS.get(case.experiment)
    if exp is not None and "seed" in inspect.signature(exp.generator).parameters and "seed" not in params:
        params["seed"] = seed
    return params


def run_inputs(case, seed, fw, config_path):
    """The firmware's ``(n, n_raw)`` SI inputs of one run: the bench twin
    simulated (deterministic in ``seed``), read as the firmware reads it."""
    from sim_harness.reference import firmware_inputs
    from sim_harness.simulator import simulate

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
        residuals, status = _evaluator(fw)(x)
        t2 = time.perf_counter()
        m = evaluate_run(bank_views(fw.design), residuals, status, case.scenario.faults,
                         fw.design.sample_time, fw.design.settings.inhibit_samples,
                         detect_window_s, recovery_s, candidates)
        t3 = time.perf_counter()
        row.update(m, ok=True, timing={"simulate_s": t1 - t0, "evaluate_s": t2 - t1, "metrics_s": t3 - t2})
    except Exception as exc:  # recorded with the run; the campaign goes on
        last = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
        where = f" ({Path(last.filename).name}:{last.lineno})" if last else ""
        row["error"] = f"{type(exc).__name__}: {exc}{where}"
    return row


def _candidates(campaign, fw):
    rule = campaign.thresholds
    out = {}
    for b in bank_views(fw.design):
        for name, N in zip(b.residuals, b.persistence):
            table = rule.persistence or {}
            out[name] = tuple(sorted(set(table.get(name, table.get("*", (N,))))))
    return out


def _client(scheduler, workers):
    from dask.distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler, timeout="30s"), None
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=logging.ERROR)
    return Client(cluster), cluster


def run_campaign(campaign: Campaign, out, config_path=None, scheduler=None, workers=2, progress=True,
                 log=print, firmware_dir=None):
    """Run (or resume) ``campaign`` into ``out``; returns the summary dict.

    Finished runs found in ``out`` are not redone; a ``out`` holding another
    campaign, spec, configuration or firmware is refused (:class:`StoreError`).
    ``firmware_dir``: an existing generate-firmware output of the same
    configuration to evaluate with (its library's digest is checked) instead
    of generating one into ``out/firmware``.
    """
    out = Path(out)
    t_start = time.perf_counter()
    fw = design_firmware_for(config_path, campaign.arith, firmware_dir or out / "firmware")
    manifest = {"tool": "tvcfdi campaign", "campaign": campaign.name, "spec_digest": campaign.digest,
                "config_digest": config_digest(config_path), "firmware_digest": fw.digest,
                "arith": campaign.arith, "runs": len(campaign.runs()), "spec": campaign.path}
    store = ResultStore(out, manifest)         # refuses a foreign or changed directory
    if firmware_dir is None:
        build_firmware(fw, config_path, log)
    else:
        _evaluator(fw)                         # DeviceError if stale, FileNotFoundError if not built
    done = store.done()
    todo = [(c, s) for c, s in campaign.runs() if (c.name, s) not in done]
    cand = _candidates(campaign, fw)
    args = (fw, config_path, campaign.detect_window_s, campaign.recovery_s, cand)
    bar = None
    if progress and todo:
        from tqdm import tqdm
        bar = tqdm(total=len(campaign.runs()), initial=len(done), unit="run", desc=campaign.name)
    stats = {"failed": 0, "false_alarms": 0}
    last_flush = time.perf_counter()

    def take(row):
        nonlocal last_flush
        store.append(row)
        stats["failed"] += not row["ok"]
        stats["false_alarms"] += len(row["false_alarms"])
        if bar is not None:
            bar.update(1)
            bar.set_postfix(stats, refresh=False)
        if time.perf_counter() - last_flush > FLUSH_S:
            store.flush()
            last_flush = time.perf_counter()

    client = cluster = None
    try:
        if todo and workers == 0 and not scheduler:
            for c, s in todo:
                take(execute(c, s, *args))
        elif todo:
            from dask.distributed import as_completed
            client, cluster = _client(scheduler, workers)
            fw_remote = client.scatter(fw, broadcast=True)
            futures = [client.submit(execute, c, s, fw_remote, *args[1:], pure=False) for c, s in todo]
            for fut in as_completed(futures):
                take(fut.result())
                fut.release()
    finally:
        store.flush()
        if bar is not None:
            bar.close()
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    rows = store.rows()
    summary = summarize(campaign, rows, fw.digest)
    write_json(out / "summary.json", summary)
    timing = {"wall_s": time.perf_counter() - t_start, "runs_this_session": len(todo),
              "workers": workers if not scheduler else None, "scheduler": scheduler,
              "per_run_mean_s": {k: (sum(r["timing"][k] for r in rows) / len(rows) if rows else 0.0)
                                 for k in ("simulate_s", "evaluate_s", "metrics_s")}}
    write_json(out / "timing.json", timing)
    from .report import write_report
    write_report(out, campaign, summary, rows, fw, config_path)
    return summary
