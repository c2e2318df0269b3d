"""Benchmark: the generated FDI on the host and its Cortex-M7 footprint.

* host throughput: samples per second of ``fdi_fly_safe_batch`` (both axes,
  preprocessing, 10 residuals, evaluation and status words) on the 200 s
  mission, against the same residuals computed with ``scipy.signal.lfilter``
  (float64, :func:`sim_harness.verify.reference.run_float64`: the prefilters and the
  residual sections, no evaluation) and against the numpy float32 reference,
  in the same run; the ratio C / scipy is printed (aim: >= 3);
* Cortex-M7: ``arm-none-eabi-size`` of the FDI object (``-O2``) and the RAM of
  one ``fdi_fly_safe_t`` (aim: < 8 KiB code, < 1 KiB RAM).

Usage::

    python3 benchmarks/bench_firmware.py [--repeat 5] [--duration 200]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import sim_harness as sh
from codegen.c.build import build_host, build_m7
from codegen.c.common import write
from codegen.c.float32 import render
from codegen.config import load_config
from codegen.apps.fly_safe import fly_safe_design
from sim_harness.verify.device import FirmwareLibrary
from sim_harness.verify.reference import firmware_inputs, run_float32, run_float64


def best_time(fn, repeat):
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--duration", type=float, default=200.0, help="s of the mission profile")
    args = ap.parse_args(argv)

    design = fly_safe_design(load_config())
    with tempfile.TemporaryDirectory() as tmp:
        src = write(render(design), tmp)
        lib = FirmwareLibrary(build_host(src, "fdi_fly_safe"), design)
        m7, state = build_m7(src, "fdi_fly_safe")
        x = firmware_inputs(design, sh.simulate(experiment="mission", duration=args.duration, progress=False))
        n = x.shape[0]
        t_c = best_time(lambda: lib.run(x, signals=False), args.repeat)
        t_sp = best_time(lambda: run_float64(design, x), args.repeat)
        t_np = best_time(lambda: run_float32(design, x), max(1, args.repeat // 2))
    print(f"samples: {n} ({args.duration:g} s at {design.sample_rate_hz:g} Hz, {len(design.axes)} axes, "
          f"{len(design.residuals)} residuals)")
    print(f"host C batch (gcc -O2):          {n / t_c:14,.0f} samples/s  ({t_c * 1e3:8.2f} ms)")
    print(f"scipy.signal.lfilter (float64):  {n / t_sp:14,.0f} samples/s  ({t_sp * 1e3:8.2f} ms)")
    print(f"numpy float32 reference:         {n / t_np:14,.0f} samples/s  ({t_np * 1e3:8.2f} ms)")
    print(f"ratio C / scipy: {t_sp / t_c:.1f}x (aim >= 3x); C / numpy float32: {t_np / t_c:.1f}x")
    if m7 is None:
        print("Cortex-M7: arm-none-eabi-gcc not installed")
    else:
        print(f"Cortex-M7 object: text {m7['text']} B, data {m7['data']} B, bss {m7['bss']} B "
              f"(aim < 8192 B code); state {state} B RAM (aim < 1024 B)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
