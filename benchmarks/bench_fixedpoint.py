"""Cortex-M7 figures of the q31 FDI against the float32 FDI, side by side:

* code size: ``arm-none-eabi-size`` of each object (``-O2``, the generator's
  M7 flags), and the state size;
* instructions per 1 ms step: each variant is linked bare-metal with a small
  driver (``bench_step`` = one ``<prefix>_step`` of both axes) and run in the
  ``unicorn`` emulator (Cortex-M7 model, Thumb-2); a code hook counts every
  executed instruction. Inputs are the simulated sine experiment (float32 SI
  for the float build, the integer codes for the q31 build), fed sample by
  sample; the count is averaged over steps after the warm-up inhibit window
  (``--skip``), so both builds run their full evaluation path.

    python3 benchmarks/bench_fixedpoint.py [--steps 1000] [--skip 400]

Instruction counts are not cycles: the M7's dual issue, the FPU latency and
the memory wait states are not modelled (unicorn executes, it does not time).
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from codegen.emit import FLAGS  # noqa: E402

BASE = 0x00010000
RAM = 0x20000000
STOP = 0x00000100  # return address: the emulation stops there

DRIVER = """#include <stddef.h>
#include "{prefix}.h"
void *memset(void *d, int c, size_t n);
void *memset(void *d, int c, size_t n) {{ unsigned char *p = d; while (n--) {{ *p++ = (unsigned char)c; }} return d; }}
static {prefix}_t st;
{type} bench_raw[{PREFIX}_N_INPUTS_TOTAL];
{type} bench_res[{PREFIX}_N_RESIDUALS_TOTAL];
uint32_t bench_status[{PREFIX}_N_STATUS_TOTAL];
void bench_init(void) {{ {prefix}_init(&st); }}
void bench_step(void) {{ {prefix}_step(&st, bench_raw, bench_res, bench_status); }}
"""


def _run(cmd):
    return subprocess.run(cmd, check=True, capture_output=True, text=True).stdout


def build(src_dir, prefix, kind, work):
    """``(elf, sizes of the FDI object, symbol table)``."""
    c_type = "float" if kind == "float32" else "int32_t"
    drv = work / f"{prefix}_bench.c"
    drv.write_text(DRIVER.format(prefix=prefix, PREFIX=prefix.upper(), type=c_type))
    flags = [*FLAGS["strict"], *FLAGS["m7"]]
    obj = work / f"{prefix}.o"
    _run(["arm-none-eabi-gcc", *flags, "-c", "-o", str(obj), str(src_dir / f"{prefix}.c")])
    size = _run(["arm-none-eabi-size", str(obj)]).splitlines()[1].split()
    elf = work / f"{prefix}.elf"
    _run(["arm-none-eabi-gcc", *flags, "-I", str(src_dir), "-nostdlib", "-nostartfiles", "-fno-tree-loop-distribute-patterns",
          "-Wl,--gc-sections",
          f"-Wl,-Ttext={BASE:#x}", f"-Wl,-Tdata={RAM:#x}", "-Wl,-e,bench_step", "-Wl,-u,bench_init",
          "-o", str(elf), str(drv), str(obj), "-lgcc"])
    syms = {}
    for line in _run(["arm-none-eabi-nm", str(elf)]).splitlines():
        parts = line.split()
        if len(parts) == 3:
            syms[parts[2]] = int(parts[0], 16)
    return elf, {"text": int(size[0]), "data": int(size[1]), "bss": int(size[2])}, syms


def emulator(elf, work):
    """A unicorn Cortex-M7 with the ELF's text and data loaded."""
    from unicorn import UC_ARCH_ARM, UC_MODE_MCLASS, UC_MODE_THUMB, Uc
    from unicorn.arm_const import UC_CPU_ARM_CORTEX_M7

    uc = Uc(UC_ARCH_ARM, UC_MODE_THUMB | UC_MODE_MCLASS)
    uc.ctl_set_cpu_model(UC_CPU_ARM_CORTEX_M7)
    uc.mem_map(0, 0x00100000)
    uc.mem_map(RAM, 0x00100000)
    for section, addr in ((".text", BASE), (".rodata", None), (".data", RAM)):
        out = work / f"{elf.stem}{section}.bin"
        _run(["arm-none-eabi-objcopy", "-O", "binary", "-j", section, str(elf), str(out)])
        blob = out.read_bytes()
        if not blob:
            continue
        if addr is None:
            hdr = _run(["arm-none-eabi-objdump", "-h", str(elf)])
            addr = next(int(ln.split()[3], 16) for ln in hdr.splitlines() if f" {section} " in ln)
        uc.mem_write(addr, blob)
    return uc


def call(uc, addr, counter):
    from unicorn.arm_const import UC_ARM_REG_LR, UC_ARM_REG_SP
    uc.reg_write(UC_ARM_REG_SP, RAM + 0x000F0000)
    uc.reg_write(UC_ARM_REG_LR, STOP | 1)
    before = counter[0]
    uc.emu_start(addr | 1, STOP)
    return counter[0] - before


def measure(src_dir, prefix, kind, rows, skip):
    from unicorn import UC_HOOK_CODE

    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        elf, size, syms = build(src_dir, prefix, kind, work)
        uc = emulator(elf, work)
        counter = [0]

        def hook(*_):
            counter[0] += 1

        uc.hook_add(UC_HOOK_CODE, hook)
        call(uc, syms["bench_init"], counter)
        counts = []
        for row in rows:
            uc.mem_write(syms["bench_raw"], row.tobytes())
            counts.append(call(uc, syms["bench_step"], counter))
        last = np.frombuffer(bytes(uc.mem_read(syms["bench_res"], rows.shape[1] // 6 * 5 * 4)), rows.dtype)
    steady = np.array(counts[skip:])
    return size, float(steady.mean()), int(steady.min()), int(steady.max()), last


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--skip", type=int, default=400, help="warm-up steps not counted (inhibit: 300)")
    args = parser.parse_args(argv)
    from codegen.config import load_config
    from codegen.design import design_firmware
    from codegen.fixedpoint import design_fixed
    from sim_harness.reference import firmware_inputs
    from sim_harness.simulator import simulate

    config = load_config(None)
    design = design_firmware(config)
    fixed = design_fixed(design, config)
    log = simulate(None, experiment="sine", duration=(args.steps + 10) / 1000.0, seed=0, progress=False)
    x = firmware_inputs(design, log)[:args.steps]
    variants = [("float32", ROOT / "generated" / "fly_safe", "fdi_fly_safe", x.astype(np.float32)),
                ("q31", ROOT / "generated" / "fly_safe_q31", "fdi_fly_safe_q31",
                 fixed.codes(x).astype(np.int32))]
    results = {k: measure(d, p, k, rows, args.skip) for k, d, p, rows in variants}
    from sim_harness.fixed_reference import run_fixed
    from sim_harness.reference import run_float32
    expect = {"float32": run_float32(design, x).residuals[-1], "q31": run_fixed(fixed, fixed.codes(x)).residuals[-1]}
    for k in results:  # the emulated step computed what the references compute
        assert np.array_equal(results[k][4].view(np.uint32), np.asarray(expect[k], results[k][4].dtype).view(np.uint32)), k
    print(f"Cortex-M7, arm-none-eabi-gcc {' '.join(FLAGS['m7'])}; {args.steps - args.skip} steps of the sine "
          f"experiment after {args.skip} warm-up steps, both axes, unicorn instruction counts")
    print(f"{'':<28}{'float32':>12}{'q31':>12}")
    for key in ("text", "data", "bss"):
        print(f"{'object ' + key + ' (B)':<28}{results['float32'][0][key]:>12}{results['q31'][0][key]:>12}")
    print(f"{'instructions/step (mean)':<28}{results['float32'][1]:>12.1f}{results['q31'][1]:>12.1f}")
    print(f"{'instructions/step (min-max)':<28}{'%d-%d' % results['float32'][2:4]:>12}"
          f"{'%d-%d' % results['q31'][2:4]:>12}")
    print("last step's residuals bit-identical to the host references: yes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
