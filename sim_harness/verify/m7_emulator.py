"""The generated FDI run on an emulated Cortex-M7 by the ``unicorn`` engine.

The generated ``<prefix>.c`` is compiled with the generator's Cortex-M7
flags (``arm-none-eabi-gcc -mcpu=cortex-m7 -mfpu=fpv5-d16 -mfloat-abi=hard
-mthumb``, ``-ffp-contract=off``), linked bare-metal with a small driver
(``bench_init``, ``bench_step`` = one ``<prefix>_step`` of every axis) and
executed instruction by instruction in unicorn's Cortex-M7 model: the
target's instruction set, FPU included, without a board. The QEMU board
target with UART and frames is ``firmware/m7/`` (docs/target.md); this one
is for batch runs and instruction counts.
"""
from __future__ import annotations

import subprocess
import tempfile
from pathlib import Path

import numpy as np

from codegen.c.build_rules import FLAGS

BASE = 0x00010000  # code
RAM = 0x20000000
STOP = 0x00000100  # return address of every call: the emulation stops there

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


def build(src_dir, prefix, c_type, work):
    """``(elf, sizes of the FDI object, symbol table)`` for ``float`` or ``int32_t`` inputs."""
    drv = work / f"{prefix}_bench.c"
    drv.write_text(DRIVER.format(prefix=prefix, PREFIX=prefix.upper(), type=c_type))
    # freestanding (no libc at link): gcc must not turn the init loops into memcpy/memset calls
    flags = [*FLAGS["strict"], *FLAGS["m7"], "-fno-tree-loop-distribute-patterns"]
    obj = work / f"{prefix}.o"
    _run(["arm-none-eabi-gcc", *flags, "-c", "-o", str(obj), str(Path(src_dir) / f"{prefix}.c")])
    size = _run(["arm-none-eabi-size", str(obj)]).splitlines()[1].split()
    elf = work / f"{prefix}.elf"
    _run(["arm-none-eabi-gcc", *flags, "-I", str(src_dir), "-nostdlib", "-nostartfiles", "-Wl,--gc-sections",
          f"-Wl,-Ttext={BASE:#x}", f"-Wl,-Tdata={RAM:#x}", "-Wl,-e,bench_step", "-Wl,-u,bench_init",
          "-o", str(elf), str(drv), str(obj), "-lgcc"])
    syms = {}
    for line in _run(["arm-none-eabi-nm", str(elf)]).splitlines():
        parts = line.split()
        if len(parts) == 3:
            syms[parts[2]] = int(parts[0], 16)
    return elf, {"text": int(size[0]), "data": int(size[1]), "bss": int(size[2])}, syms


def emulator(elf, work):
    """A unicorn Cortex-M7 with the ELF's text, rodata and data loaded."""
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


def call(uc, addr):
    """Run the function at ``addr`` to its return."""
    from unicorn.arm_const import UC_ARM_REG_LR, UC_ARM_REG_SP

    uc.reg_write(UC_ARM_REG_SP, RAM + 0x000F0000)
    uc.reg_write(UC_ARM_REG_LR, STOP | 1)
    uc.emu_start(addr | 1, STOP)


def run_on_m7(src_dir, prefix, rows, n_residuals, n_status, count=False):
    """Step the emulated target through ``rows`` (n x N_INPUTS_TOTAL, float32 or
    int32). Returns ``(residuals, status, instructions per step or None, object sizes)``."""
    rows = np.ascontiguousarray(rows)
    c_type = "float" if rows.dtype == np.float32 else "int32_t"
    if c_type == "int32_t" and rows.dtype != np.int32:
        raise ValueError("rows must be float32 or int32")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        elf, size, syms = build(src_dir, prefix, c_type, work)
        uc = emulator(elf, work)
        counter = [0]
        if count:
            from unicorn import UC_HOOK_CODE

            def hook(*_):
                counter[0] += 1
            uc.hook_add(UC_HOOK_CODE, hook)
        call(uc, syms["bench_init"])
        res = np.empty((rows.shape[0], n_residuals), rows.dtype)
        status = np.empty((rows.shape[0], n_status), np.uint32)
        counts = np.zeros(rows.shape[0], np.int64)
        for k, row in enumerate(rows):
            uc.mem_write(syms["bench_raw"], row.tobytes())
            before = counter[0]
            call(uc, syms["bench_step"])
            counts[k] = counter[0] - before
            res[k] = np.frombuffer(bytes(uc.mem_read(syms["bench_res"], n_residuals * 4)), rows.dtype)
            status[k] = np.frombuffer(bytes(uc.mem_read(syms["bench_status"], n_status * 4)), np.uint32)
    return res, status, (counts if count else None), size
