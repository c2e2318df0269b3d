"""Cortex-M7 figures of the generated two-axis FDI (QEMU mps2-an500):

* instructions per 1 ms step: the M7_BENCH firmware steps N times; QEMU runs
  one instruction per translation block (-singlestep -d exec,nochain) and
  every executed instruction is attributed to its function symbol; the
  functions defined by the generated FDI source (fdi_fly_safe.c: the step and
  everything it calls, found with arm-none-eabi-nm) are summed and divided by
  N; the node's frame handling and the benchmark's input generation are not;
* code and RAM size of the serial firmware (arm-none-eabi-size);
* wall time of the 30 s sine experiment (Section 6.3 faults, Fig. 18) run
  through the serial transport on the emulated target over ``--lanes`` UARTs
  (default 4, docs/frames.md), bytes and time per sample, bit-exactness checked.
  QEMU 7.2 moves one byte per UART per main-loop iteration (~60-80 us on a
  2-core VM), all UARTs in the same iteration: 1 lane ~4.5 ms per sample,
  4 lanes ~0.6 ms (docs/target.md).

    python3 benchmarks/bench_m7.py [--steps 200] [--duration 30] [--lanes 4]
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

from sim_harness.verify.transports.node_build import m7_elf, m7_size

FDI_SOURCE = ROOT / "generated" / "fly_safe" / "fdi_fly_safe.c"


def fdi_functions():
    """Names of the functions the generated FDI source defines (Cortex-M7 build)."""
    from codegen.c.build_rules import FLAGS
    obj = Path(tempfile.mkdtemp()) / "fdi.o"
    subprocess.run(["arm-none-eabi-gcc", *FLAGS["m7"], "-c", str(FDI_SOURCE), "-o", str(obj)], check=True)
    out = subprocess.run(["arm-none-eabi-nm", "--defined-only", str(obj)], check=True, capture_output=True,
                         text=True).stdout
    return {line.split()[2] for line in out.splitlines() if line.split()[1] in "tT"}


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
    mine = fdi_functions()
    fdi = sum(v for k, v in diff.items() if k in mine)
    return fdi, dict(sorted(diff.items(), key=lambda kv: -kv[1]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--lanes", type=int, default=4, help="serial lanes (UARTs): 1, 2 or 4")
    args = ap.parse_args(argv)
    fdi, per_fn = instructions_per_step(args.steps)
    print(f"instructions per 1 ms two-axis FDI step (Cortex-M7, QEMU count): {fdi:.0f}")
    print("  per function per step: " + ", ".join(f"{k} {v:.0f}" for k, v in per_fn.items() if v >= 1)
          + " (main: the benchmark's input generation; tf_node_*: the node, not counted)")
    print(f"  = {fdi / 600e3 * 100:.3f} % of a 600 MHz core's 1 ms (at 1 instruction per cycle)")
    size = m7_size(m7_elf("fdi"))
    print(f"serial firmware size: text {size['text']} B (code + constants), data {size['data']} B, "
          f"bss {size['bss']} B (incl. 16384 B stack)")
    from sim_harness.verify.transports.verify import verify
    t0 = time.perf_counter()
    v = verify("sine", ROOT / "scenarios" / "ma_beta_then_ya.toml", "serial", "m7", duration=args.duration,
               lanes=args.lanes)
    total = time.perf_counter() - t0
    from codegen.config import load_config
    from sim_harness.verify.transports import SerialCodec
    codec = SerialCodec(load_config().frames)
    down = len(codec.encode("sample", 0x1234, bytes(range(1, 49))))
    up = len(codec.encode("output", 0x1234, bytes(range(1, 59))))
    print(f"{args.duration:.0f} s sine through serial on the emulated M7, {args.lanes} lane(s): "
          f"transport {v.run.wall_s:.1f} s wall, {total:.1f} s with simulation and references; "
          f"bit-exact {v.bit_exact}")
    print(f"  {v.run.wall_s / v.samples * 1e3:.3f} ms per sample for ~{down} B to the M7 and ~{up} B back "
          f"({v.run.wall_s / v.samples / down * 1e6 * args.lanes:.0f} us per byte per lane)")
    print(v.report())
    return 0 if v.bit_exact else 1


if __name__ == "__main__":
    sys.exit(main())
