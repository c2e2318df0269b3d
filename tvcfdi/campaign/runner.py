"""``run_campaign``: every (case, seed) of a campaign as a Dask task, stored
as it arrives, resumable; then the summary and the report.

Runs (:func:`tvcfdi.campaign.execution.execute`) go to a local cluster
(``workers`` processes, one thread each) or to an existing scheduler
(``scheduler="tcp://host:port"``, checked and connected to before anything
is written); ``workers=0`` runs them in this process (for debugging and the
benchmark's baseline). The out directory is locked for the whole call
(:class:`~tvcfdi.campaign.store.ResultStore`).
"""
from __future__ import annotations

import logging
import re
import socket
import time
from pathlib import Path

from tvcfdi.bench import load_bench
from tvcfdi.campaign.execution import (build_firmware, config_digest, design_firmware_for, evaluator, execute,
                                        metrics_digest)
from tvcfdi.campaign.metrics import bank_views
from tvcfdi.campaign.report import write_report
from tvcfdi.campaign.spec import Campaign
from tvcfdi.campaign.store import ResultStore, write_json
from tvcfdi.campaign.summary import summarize
from tvcfdi.campaign.tables import write_tables

FLUSH_S = 2.0
#: seconds to reach a scheduler (the TCP connection, then the Dask handshake)
CONNECT_S = 10.0
ADDRESS = re.compile(r"^(?:(tcp|tls)://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$")


class SchedulerError(ValueError):
    """``--scheduler``: not an address, or nothing answers there."""


def check_scheduler(address):
    """``(host, port)`` of a ``[tcp://|tls://]HOST:PORT`` scheduler address that
    accepts a TCP connection within :data:`CONNECT_S`, else :class:`SchedulerError`."""
    m = ADDRESS.match(address or "")
    if not m:
        raise SchedulerError(f"--scheduler {address!r}: expected tcp://HOST:PORT (or tls://HOST:PORT)")
    host, port = m.group(2).strip("[]"), int(m.group(3))
    if not 1 <= port <= 65535:
        raise SchedulerError(f"--scheduler {address!r}: port {port} is not in 1..65535")
    try:
        socket.create_connection((host, port), timeout=CONNECT_S).close()
    except OSError as exc:
        raise SchedulerError(f"--scheduler {address!r}: cannot connect ({exc.strerror or exc}); "
                             "is a Dask scheduler running there?") from None
    return host, port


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
        try:
            return Client(scheduler, timeout=f"{CONNECT_S:g}s"), None
        except (OSError, TimeoutError) as exc:
            raise SchedulerError(f"--scheduler {scheduler!r}: no Dask scheduler answers ({exc})") from None
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address=":0", silence_logs=logging.ERROR)
    return Client(cluster), cluster


def run_campaign(campaign: Campaign, out, config=None, scheduler=None, workers=2, progress=True,
                 log=print, firmware_dir=None):
    """Run (or resume) ``campaign`` into ``out``; returns the summary dict.

    ``config``: the bench, a :class:`~tvcfdi.bench.Bench` or its path (default
    the built-in), read once: the design comes from its generator view, every
    run simulates its twin view (sent to the Dask workers once, not re-read).

    Finished runs found in ``out`` are not redone; a ``out`` holding another
    campaign, spec, configuration or firmware is refused (:class:`StoreError`).
    ``firmware_dir``: an existing generate-firmware output of the same
    configuration to evaluate with (its library's digest is checked) instead
    of generating one into ``out/firmware``.
    """
    out = Path(out)
    t_start = time.perf_counter()
    bench = load_bench(config)
    client = cluster = None
    if scheduler:
        check_scheduler(scheduler)            # before anything is written
        client, cluster = _client(scheduler, workers)
    try:
        fw = design_firmware_for(bench, campaign.arith, firmware_dir or out / "firmware")
        manifest = {"tool": "tvcfdi campaign", "campaign": campaign.name, "spec_digest": campaign.digest,
                    "config_digest": config_digest(bench), "firmware_digest": fw.digest,
                    "arith": campaign.arith, "metrics_digest": metrics_digest(), "runs": len(campaign.runs()),
                    "spec": campaign.path}
        store = ResultStore(out, manifest, log)     # locks; refuses a foreign, changed or busy directory
    except BaseException:
        if client is not None:
            client.close()
        raise
    try:
        return _run(campaign, out, store, fw, bench, client, scheduler, workers, progress, log,
                    firmware_dir, t_start)
    finally:
        store.close()
        if client is not None:
            client.close()


def _run(campaign, out, store, fw, bench, client, scheduler, workers, progress, log, firmware_dir, t_start):
    """:func:`run_campaign` once the directory is locked (and the scheduler connected)."""
    if firmware_dir is None:
        build_firmware(fw, bench, log)
    else:
        evaluator(fw)                         # DeviceError if stale, FileNotFoundError if not built
    done = store.done()
    todo = [(c, s) for c, s in campaign.runs() if (c.name, s) not in done]
    cand = _candidates(campaign, fw)
    args = (fw, bench.twin, campaign.detect_window_s, campaign.recovery_s, cand, campaign.edges)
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

    cluster = None
    try:
        if todo and workers == 0 and not scheduler:
            for c, s in todo:
                take(execute(c, s, *args))
        elif todo:
            from dask.distributed import as_completed
            if client is None:
                client, cluster = _client(scheduler, workers)
            fw_remote, twin_remote = client.scatter([fw, bench.twin], broadcast=True)   # sent once
            futures = [client.submit(execute, c, s, fw_remote, twin_remote, *args[2:], pure=False)
                       for c, s in todo]
            for fut in as_completed(futures):
                take(fut.result())
                fut.release()
    finally:
        store.flush()
        if bar is not None:
            bar.close()
        if cluster is not None:
            client.close()
            cluster.close()
    rows = store.rows()
    summary = summarize(campaign, rows, fw.digest)
    write_json(out / "summary.json", summary)
    write_tables(out, campaign, rows, store.manifest)
    timing = {"wall_s": time.perf_counter() - t_start, "runs_this_session": len(todo),
              "workers": workers if not scheduler else None, "scheduler": scheduler,
              "per_run_mean_s": {k: (sum(r["timing"][k] for r in rows) / len(rows) if rows else 0.0)
                                 for k in ("simulate_s", "evaluate_s", "metrics_s")}}
    write_json(out / "timing.json", timing)
    write_report(out, campaign, summary, rows, fw, bench)
    return summary
