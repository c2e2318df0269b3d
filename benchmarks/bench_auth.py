"""Cost of the MAC check of a secured frame (tvcfdi_auth.c: HMAC-SHA-256 with the
key blocks precomputed at init, i.e. two SHA-256 compressions of the inner
and outer blocks, truncated to 64 bits, constant-time compare, freshness
check) on the Cortex-M7, against one two-axis FDI step. It runs on the
control/parameter path (one per reset, stats request or parameter-record
word), never in the 1 ms step.

* Cortex-M7 instructions (QEMU mps2-an500, ``-singlestep -d exec,nochain``, as
  benchmarks/bench_update.py): the M7_BENCH firmware with M7_BENCH_MACS = 0 or
  M checks of one secured CAN parameter payload (18 bytes), the difference / M;
* host time (gcc -O2, the node library via ctypes is too coarse: a C loop).

    python3 benchmarks/bench_auth.py [--checks 200]
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_update import m7_instructions, per_call  # noqa: E402

from codegen.c.build_rules import FLAGS  # noqa: E402
from sim_harness.verify.transports.auth import key_header, load_key  # noqa: E402
from sim_harness.verify.transports.node_build import FRAMES_DIR  # noqa: E402

HOST_BENCH = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "tvcfdi_frames.h"
#include "tvcfdi_auth.h"
static tf_auth_t a;
static uint8_t s[TF_CAN_SECURED_BYTES];
volatile uint32_t sink;
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
int main(void)
{
    const uint32_t N = 200000u;
    uint32_t n;
    double t0;
    tf_auth_init(&a);
    tf_auth_sign(&a, 0x0F0u, 1u, s, TF_CAN_SECURED_DATA);
    t0 = now();
    for (n = 0u; n < N; ++n) {
        s[0] = (uint8_t)n;            /* a forged payload each time: the whole MAC, then refused */
        sink += (uint32_t)tf_auth_check(&a, 0x0F0u, s, TF_CAN_SECURED_BYTES);
    }
    printf("%.1f\n", (now() - t0) / N * 1e9);
    return 0;
}
"""


def host_ns():
    d = Path(tempfile.mkdtemp())
    (d / "bench.c").write_text(HOST_BENCH)
    (d / "tvcfdi_key.h").write_text(key_header(load_key()))
    exe = d / "bench"
    subprocess.run(["gcc", *FLAGS["host"], "-std=c99", '-DTVCFDI_KEY_HEADER="tvcfdi_key.h"', "-I", str(d),
                    "-I", str(FRAMES_DIR), "-o", str(exe), str(d / "bench.c"), str(FRAMES_DIR / "tvcfdi_auth.c")],
                   check=True)
    return float(subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checks", type=int, default=200)
    ap.add_argument("--steps", type=int, default=200)
    args = ap.parse_args(argv)
    load_key()      # a clear error now if TVCFDI_KEY_FILE is not set
    base = m7_instructions(0, None, bench_macs=0)
    step, _ = per_call(base, m7_instructions(args.steps, None, bench_macs=0), args.steps)
    mac, mac_fn = per_call(base, m7_instructions(0, None, bench_macs=args.checks), args.checks)
    print("Cortex-M7 (QEMU instruction count), per call, all instructions executed:")
    print(f"  one two-axis FDI step (baseline)     {step:8.0f}")
    print(f"  one MAC check (18-byte payload)      {mac:8.0f}  "
          f"({', '.join(f'{k} {v:.0f}' for k, v in mac_fn.items())})")
    print(f"  check / step = {mac / step:.2f}; at 600 MHz and 1 instruction per cycle: {mac / 600:.2f} us; "
          f"a 33-word parameter record: {33 * mac / 600:.0f} us of MAC checks")
    print(f"host (gcc -O2), mean of 200000 checks: {host_ns():.0f} ns")
    return 0


if __name__ == "__main__":
    sys.exit(main())
