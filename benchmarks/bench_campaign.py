"""Benchmark: campaign throughput, in-process loop against 1 and 2 Dask workers.

N runs of a fault-free 30 s sine with both axes moving (the issue's aim:
1,000 such runs within 5 minutes on a 2-core machine), each simulated by the
bench twin and evaluated by the generated C (float32), as ``tvcfdi
campaign`` does. Every mode starts from a fresh temporary directory; the
firmware is generated once beforehand (not timed).

Prints per mode: wall time of ``run_campaign``, runs per minute, the time the
main process spent starting the cluster, in storage (Parquet flushes and
reads), in the summary and the report, and the per-run means of the workers'
simulation, C evaluation and metrics (the rows' ``timing``). Also the
projected wall time of ``--aim`` runs at the measured steady rate, and the
CPU time per run (in-process: of the runs; Dask: of all worker processes,
sampled with psutil) with the rate two idle cores would bound (the machine
may be shared: wall times then say more about the load). Usage::

    python3 benchmarks/bench_campaign.py [--runs 100] [--modes 0,1,2] [--duration 30]
    python3 benchmarks/bench_campaign.py --runs 1000 --modes 2

Mode 0 is the plain in-process loop (``workers=0``). Times only, no
assertions; the machine's load average is printed since it is shared.
"""
from __future__ import annotations

import argparse
import functools
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tvcfdi.campaign import load_campaign, run_campaign, runner, store  # noqa: E402
from tvcfdi.campaign.store import ResultStore  # noqa: E402


def _spec(runs, duration):
    return load_campaign({"campaign": {"name": "bench", "seeds": {"start": 1000, "count": runs}},
                          "case": [{"name": "sine_both", "experiment": "sine", "axes": ["pitch", "yaw"],
                                    "duration_s": duration}]})


class Clock:
    """Main-process time inside a few campaign functions, by wrapping them for one measurement."""

    TARGETS = {"execute": (runner, "execute"), "cluster": (runner, "_client"),
               "storage_flush": (store.ResultStore, "flush"),
               "storage_read": (store.ResultStore, "rows"), "report": (runner, "write_report")}

    def __init__(self):
        self.spent = dict.fromkeys(self.TARGETS, 0.0)
        self.cpu = dict.fromkeys(self.TARGETS, 0.0)
        self.saved = {}

    def __enter__(self):
        for key, (owner, name) in self.TARGETS.items():
            fn = getattr(owner, name)
            self.saved[key] = fn
            setattr(owner, name, self._timed(key, fn))
        return self

    def _timed(self, key, fn):
        @functools.wraps(fn)
        def wrapper(*args, **kwargs):
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                self.spent[key] += time.perf_counter() - t0
                self.cpu[key] += time.process_time() - c0
        return wrapper

    def __exit__(self, *exc):
        for key, (owner, name) in self.TARGETS.items():
            setattr(owner, name, self.saved[key])


class ChildCPU:
    """CPU seconds of this process's descendants (Dask nannies and workers), sampled
    every ``period`` s by a thread: the last reading of each process counts."""

    def __init__(self, period=0.25):
        import threading
        self.period, self.seen, self.stop = period, {}, threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        import psutil
        me = psutil.Process()
        while not self.stop.wait(self.period):
            for child in me.children(recursive=True):
                try:
                    t = child.cpu_times()
                    self.seen[child.pid] = t.user + t.system
                except psutil.Error:
                    pass

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join()

    @property
    def seconds(self):
        return sum(self.seen.values())


def measure(workers, spec, firmware):
    """One campaign from scratch with ``workers`` (0: in-process); a dict of figures."""
    with tempfile.TemporaryDirectory(prefix=f"bench_campaign_w{workers}_") as tmp:
        out = Path(tmp) / "out"
        with Clock() as clock, ChildCPU() as children:
            t0 = time.perf_counter()
            summary = run_campaign(spec, out, workers=workers, progress=False, firmware_dir=firmware,
                                   log=lambda m: None)
            wall = time.perf_counter() - t0
        rows = ResultStore.read(out)
    ok = [r for r in rows if r["ok"]]
    mean = {k: sum(r["timing"][k] for r in ok) / max(1, len(ok)) for k in ("simulate_s", "evaluate_s", "metrics_s")}
    runs_s = wall - clock.spent["cluster"] - clock.spent["report"]
    return {"workers": workers, "wall": wall, "runs": len(rows), "failed": len(rows) - len(ok),
            "false_alarms": summary["totals"]["false_alarms"], "rate": 60.0 * len(rows) / wall,
            "steady": 60.0 * len(rows) / runs_s, "cpu_per_run": (clock.cpu["execute"] + children.seconds) / len(rows),
            **clock.spent, **mean}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100, help="runs per mode (default 100)")
    ap.add_argument("--duration", type=float, default=30.0, help="s per run (default 30)")
    ap.add_argument("--modes", default="0,1,2", help="comma-separated worker counts; 0 = in-process loop")
    ap.add_argument("--aim", type=int, default=1000, help="runs to project the wall time for (default 1000)")
    args = ap.parse_args(argv)
    try:
        modes = [int(m) for m in args.modes.split(",")]
        if any(m < 0 for m in modes) or args.runs < 1 or args.duration <= 0:
            raise ValueError
    except ValueError:
        print(f"bench_campaign: bad --modes {args.modes!r} / --runs / --duration", file=sys.stderr)
        return 2
    spec = _spec(args.runs, args.duration)
    with tempfile.TemporaryDirectory(prefix="bench_campaign_fw_") as fwdir:
        from tvcfdi.fly_safe_firmware import generate_fly_safe as generate
        firmware = Path(fwdir) / "fly_safe"
        t0 = time.perf_counter()
        generate(out=firmware, cases=[("short sine", "sine", None)], log=lambda m: None)
        runner.design_firmware_for(None, spec.arith, firmware)      # the design, cached per process
        print(f"firmware generated and built in {time.perf_counter() - t0:.1f} s (not timed below)")
        print(f"{args.runs} runs x {args.duration:g} s fault-free sine, pitch and yaw moving; "
              f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} before")
        results = []
        for w in modes:
            results.append(measure(w, spec, firmware))
            print(f"  done: {'in-process' if w == 0 else f'{w} worker(s)'} "
                  f"(load average {os.getloadavg()[0]:.2f})", flush=True)
    head = (f"{'mode':<12}{'wall s':>8}{'runs/min':>10}{'steady':>8}{'cluster s':>10}{'store s':>9}"
            f"{'report s':>9}{'sim ms':>8}{'C ms':>7}{'metr ms':>8}{'fail':>6}{'FA':>4}")
    print(head)
    print("-" * len(head))
    for r in results:
        name = "in-process" if r["workers"] == 0 else f"dask x{r['workers']}"
        print(f"{name:<12}{r['wall']:>8.1f}{r['rate']:>10.1f}{r['steady']:>8.1f}{r['cluster']:>10.2f}"
              f"{r['storage_flush'] + r['storage_read']:>9.2f}{r['report']:>9.2f}{1e3 * r['simulate_s']:>8.0f}"
              f"{1e3 * r['evaluate_s']:>7.1f}{1e3 * r['metrics_s']:>8.0f}{r['failed']:>6}{r['false_alarms']:>4}")
    print("runs/min: over the whole run_campaign call; steady: without cluster start-up and report.")
    print("store: main-process Parquet flushes and reads; sim/C/metr: per-run means inside the workers.")
    print("CPU time per run (in-process: the runs; Dask: all worker processes), and the bound it sets on 2 "
          "idle cores:")
    for r in results:
        name = "in-process" if r["workers"] == 0 else f"dask x{r['workers']}"
        print(f"  {name:<12}{1e3 * r['cpu_per_run']:6.0f} ms CPU (wall {1e3 * r['wall'] / r['runs']:.0f} ms): "
              f"<= {120.0 / r['cpu_per_run']:.0f} runs/min, {args.aim} runs in >= "
              f"{args.aim * r['cpu_per_run'] / 2 / 60:.1f} min")
    for r in results:
        name = "in-process" if r["workers"] == 0 else f"dask x{r['workers']}"
        fixed = r["cluster"] + r["report"]
        print(f"projected {args.aim} runs, {name}: {(fixed + 60.0 * args.aim / r['steady']) / 60.0:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
