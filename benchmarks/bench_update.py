"""Cost of the on-target coefficient update (fdi_fly_safe_update_apply: copy of
the table into the shadow, the canonical double program of one axis, float32
rounding, finiteness and pole checks), against one two-axis FDI step:

* Cortex-M7 instructions (QEMU mps2-an500, ``-singlestep -d exec,nochain`` as
  benchmarks/bench_m7.py): the M7_BENCH firmware with 0 or N steps and 0 or M
  updates; every executed instruction counted, the differences divided by N, M;
* host time (gcc -O2 -ffp-contract=off, a C loop timed with clock_gettime).

    python3 benchmarks/bench_update.py [--steps 200] [--updates 200]
"""
from __future__ import annotations

import argparse
import collections
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from codegen.c.build_rules import FLAGS
from sim_harness.verify.transports.node_build import FDI_DIR, m7_elf

HOST_BENCH = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "fdi_fly_safe_update.h"
static fdi_fly_safe_t fdi;
static fdi_fly_safe_update_t upd;
volatile uint32_t sink;
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
int main(void)
{
    float raw[FDI_FLY_SAFE_N_INPUTS_TOTAL], res[FDI_FLY_SAFE_N_RESIDUALS_TOTAL];
    uint32_t status[FDI_FLY_SAFE_N_STATUS_TOTAL], n, k;
    const uint32_t N = 200000u;
    double t0, t1, t2;
    fdi_fly_safe_init(&fdi);
    fdi_fly_safe_update_init(&upd);
    t0 = now();
    for (n = 0u; n < N; ++n) {
        for (k = 0u; k < FDI_FLY_SAFE_N_INPUTS_TOTAL; ++k) raw[k] = 0.001f * (float)((n * 7u + k * 13u) % 97u);
        fdi_fly_safe_step_with(&fdi, fdi_fly_safe_update_begin_step(&upd), raw, res, status);
        sink += status[0];
    }
    t1 = now();
    for (n = 0u; n < N; ++n) {
        fdi_fly_safe_params_t p = fdi_fly_safe_default_params[n % 2u];
        p.k_s *= 1.0 + 0.001 * (double)(n % 7u);
        sink += fdi_fly_safe_update_apply(&upd, n % 2u, &p);
    }
    t2 = now();
    printf("%.1f %.1f\n", (t1 - t0) / N * 1e9, (t2 - t1) / N * 1e9);
    return 0;
}
"""


def m7_instructions(steps, updates, **bench):
    """Executed instructions by function of the M7_BENCH firmware (``bench``: more m7_elf options)."""
    log = Path(tempfile.mkdtemp()) / "exec.log"
    subprocess.run(["qemu-system-arm", "-M", "mps2-an500", "-display", "none", "-monitor", "none",
                    "-serial", "null", "-semihosting-config", "enable=on,target=native", "-singlestep",
                    "-d", "exec,nochain", "-D", str(log),
                    "-kernel", str(m7_elf("fdi", bench_steps=steps, bench_updates=updates, **bench))],
                   check=True, timeout=600)
    return collections.Counter(line.split()[-1] for line in log.open() if line.startswith("Trace"))


def per_call(base, run, n):
    diff = {k: (run[k] - base.get(k, 0)) / n for k in run}
    return sum(diff.values()), {k: v for k, v in sorted(diff.items(), key=lambda kv: -kv[1]) if v >= 1}


def host_times():
    d = Path(tempfile.mkdtemp())
    (d / "bench.c").write_text(HOST_BENCH)
    exe = d / "bench"
    subprocess.run(["gcc", *FLAGS["host"], "-std=c99", "-I", str(FDI_DIR), "-o", str(exe), str(d / "bench.c"),
                    str(FDI_DIR / "fdi_fly_safe.c"), str(FDI_DIR / "fdi_fly_safe_update.c")], check=True)
    step, upd = (float(v) for v in subprocess.run([str(exe)], capture_output=True, text=True,
                                                   check=True).stdout.split())
    return step, upd


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--updates", type=int, default=200)
    args = ap.parse_args(argv)
    base = m7_instructions(0, 0)
    step, step_fn = per_call(base, m7_instructions(args.steps, 0), args.steps)
    upd, upd_fn = per_call(base, m7_instructions(0, args.updates), args.updates)
    print("Cortex-M7 (QEMU instruction count), per call, all instructions executed:")
    print(f"  one two-axis FDI step (baseline)      {step:8.0f}  ({', '.join(f'{k} {v:.0f}' for k, v in step_fn.items())})")
    print(f"  one axis coefficient update           {upd:8.0f}  ({', '.join(f'{k} {v:.0f}' for k, v in upd_fn.items())})")
    print(f"  update / step = {upd / step:.2f}; at 600 MHz and 1 instruction per cycle: {upd / 600:.2f} us")
    hs, hu = host_times()
    print(f"host (gcc -O2 -ffp-contract=off), mean of 200000 calls: step {hs:.0f} ns, update {hu:.0f} ns "
          f"(update / step = {hu / hs:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
