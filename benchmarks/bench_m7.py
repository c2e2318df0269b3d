"""Cortex-M7 figures of the generated two-axis FDI (QEMU mps2-an500):

* instructions per 1 ms step: the M7_BENCH firmware steps N times; QEMU runs
  one instruction per translation block (-singlestep -d exec,nochain) and
  every executed instruction is attributed to its function symbol; the FDI's
  functions (fdi_fly_safe_step and what it calls) are summed and divided by N;
* code and RAM size of the serial firmware (arm-none-eabi-size);
* wall time of the 30 s sine experiment (Section 6.3 faults, Fig. 18) run
  through the serial transport on the emulated target, bit-exactness checked.

    python3 benchmarks/bench_m7.py [--steps 200] [--duration 30]
"""
from __future__ import annotations

import argparse
import collections
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from sim_harness.transports.build import m7_elf, m7_size  # noqa: E402

FDI_FUNCTIONS = ("fdi_fly_safe_step", "preprocess", "bank_step")


def instructions_per_step(steps):
    counts = {}
    for n in (0, steps):
        log = Path(tempfile.mkdtemp()) / "exec.log"
        subprocess.run(["qemu-system-arm", "-M", "mps2-an500", "-display", "none", "-monitor", "none",
                        "-serial", "null", "-semihosting-config", "enable=on,target=native", "-singlestep",
                        "-d", "exec,nochain", "-D", str(log), "-kernel", str(m7_elf("fdi", bench_steps=n))],
                       check=True, timeout=300)
        c = collections.Counter(line.split()[-1] for line in log.open() if line.startswith("Trace"))
        counts[n] = c
    diff = {k: (counts[steps][k] - counts[0][k]) / steps for k in counts[steps]}
    fdi = sum(v for k, v in diff.items() if k in FDI_FUNCTIONS or k.startswith("fdi_fly_safe"))
    return fdi, dict(sorted(diff.items(), key=lambda kv: -kv[1]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--duration", type=float, default=30.0)
    args = ap.parse_args(argv)
    fdi, per_fn = instructions_per_step(args.steps)
    print(f"instructions per 1 ms two-axis FDI step (Cortex-M7, QEMU count): {fdi:.0f}")
    print("  per function per step: " + ", ".join(f"{k} {v:.0f}" for k, v in per_fn.items() if v >= 1))
    print(f"  = {fdi / 600e3 * 100:.3f} % of a 600 MHz core's 1 ms (at 1 instruction per cycle)")
    size = m7_size(m7_elf("fdi"))
    print(f"serial firmware size: text {size['text']} B (code + constants), data {size['data']} B, "
          f"bss {size['bss']} B (incl. 16384 B stack)")
    from sim_harness.transports.verify import verify
    t0 = time.perf_counter()
    v = verify("sine", ROOT / "scenarios" / "ma_beta_then_ya.toml", "serial", "m7", duration=args.duration)
    total = time.perf_counter() - t0
    print(f"{args.duration:.0f} s sine through serial on the emulated M7: transport {v.run.wall_s:.1f} s wall, "
          f"{total:.1f} s with simulation and references; bit-exact {v.bit_exact}")
    print(v.report())
    return 0 if v.bit_exact else 1


if __name__ == "__main__":
    sys.exit(main())
