"""Builds of the FDI node: the frame codec and node generated from the
frame specification, with the generated FDI (or the echo model), as

* a host shared library (ctypes: the CAN transport's device side, decoder tests),
* a host tty program (the serial transport's device side),
* a Cortex-M7 ELF for QEMU ``mps2-an500`` (firmware/m7, docs/target.md).

Outputs are cached in the user's private build cache
(:mod:`sim_harness.sim.cache`: 0700, owner and digest checked before an
entry is used), keyed by a hash of every source and flag, built in a
private stage and published by one rename, so parallel test workers share
them safely.

The authentication key (tvcfdi_auth.c) comes from the key file named by
``TVCFDI_KEY_FILE`` (or ``key_file=``): it becomes ``tvcfdi_key.h`` in the
build directory (outside the repository) and ``-DTVCFDI_KEY_HEADER``.
"""
from __future__ import annotations

import hashlib
import shutil
import subprocess
from pathlib import Path

from codegen.c.common import write
from codegen.c.build_rules import FLAGS
from codegen.c.frame_layer import render
from codegen.config import load_config

from sim_harness.sim.cache import cache_dir, publish, staging_dir, verified
from sim_harness.verify.transports.auth import key_header, load_key

ROOT = Path(__file__).resolve().parents[3]
FDI_DIR = ROOT / "generated" / "fly_safe"
FDI_PREFIX = "fdi_fly_safe"
FIRMWARE = ROOT / "firmware"
STRICT = FLAGS["strict"]
HOST = STRICT + ["-O2", "-ffp-contract=off"]
M7 = STRICT + FLAGS["m7"][1:] + ["-O2", "-g"]
M7_LINK = ["-nostartfiles", "--specs=nano.specs", "-Wl,--gc-sections", "-T", str(FIRMWARE / "m7" / "link.ld")]


class BuildError(RuntimeError):
    """A compiler or linker failed; the message has its output."""


def fdi_available(fdi_dir=FDI_DIR):
    return (Path(fdi_dir) / f"{FDI_PREFIX}.c").exists()


KEY_HEADER = "tvcfdi_key.h"
KEY_DEFINE = f'-DTVCFDI_KEY_HEADER="{KEY_HEADER}"'


def _sources(model, config, fdi_dir, key_file=None):
    files = render(load_config(config).required("frames"), FDI_PREFIX)
    srcs = {k: v for k, v in files.items() if k.endswith((".c", ".h"))}
    srcs[KEY_HEADER] = key_header(load_key(key_file))      # made here, never committed
    if model == "fdi":
        for ext in (".c", ".h"):
            for name in (FDI_PREFIX, FDI_PREFIX + "_update"):     # the FDI and its coefficient update
                srcs[name + ext] = (Path(fdi_dir) / (name + ext)).read_text()
    elif model != "echo":
        raise ValueError(f"model {model!r}: 'fdi' or 'echo'")
    return srcs


def _cached(kind, srcs, extra, cmd_of):
    """Build ``kind`` from ``srcs`` {name: text} + ``extra`` files once per content hash."""
    h = hashlib.sha256(kind.encode())
    for name in sorted(srcs):
        h.update(name.encode() + b"\0" + srcs[name].encode())
    for p in extra:
        h.update(Path(p).read_bytes())
    h.update(" ".join(cmd_of(Path("x"), Path("y"))).encode())
    cache = cache_dir()
    target = cache / f"{kind}-{h.hexdigest()[:16]}" / kind
    if verified(target):
        return target
    stage = staging_dir(cache, target.parent.name)
    write(srcs, stage)
    proc = subprocess.run(cmd_of(stage, stage / kind), capture_output=True, text=True)
    if proc.returncode != 0:
        shutil.rmtree(stage, ignore_errors=True)
        raise BuildError(f"building {kind} failed:\n{' '.join(cmd_of(stage, stage / kind))}\n{proc.stderr}")
    for name in srcs:                 # the key header holds the secret: not kept beside the build
        (stage / name).unlink()
    publish(stage, target)
    return verified(target)


def _c_files(srcs, d):
    return [str(d / n) for n in sorted(srcs) if n.endswith(".c")]


def _defs(model):
    return ["-DTVCFDI_NODE_ECHO"] if model == "echo" else []


def host_library(model="fdi", config=None, fdi_dir=FDI_DIR, cc="gcc", extra_flags=(), key_file=None):
    """``libtvcfdi_node.so``: node + codec (+ FDI), host gcc, -ffp-contract=off."""
    srcs = _sources(model, config, fdi_dir, key_file)
    return _cached("libtvcfdi_node.so", srcs, [], lambda d, out: [
        cc, *HOST, *extra_flags, *_defs(model), KEY_DEFINE, "-fPIC", "-shared", "-I", str(d), "-o", str(out),
        *_c_files(srcs, d), "-lm"])


def tty_program(model="fdi", config=None, fdi_dir=FDI_DIR, cc="gcc", key_file=None):
    """``tty_node``: the node on a file descriptor or tty path (serial transport)."""
    srcs = _sources(model, config, fdi_dir, key_file)
    main = FIRMWARE / "host" / "tty_node.c"
    return _cached("tty_node", srcs, [main], lambda d, out: [
        cc, *HOST, *_defs(model), KEY_DEFINE, "-I", str(d), "-o", str(out), *_c_files(srcs, d), str(main), "-lm"])


def m7_elf(model="fdi", config=None, fdi_dir=FDI_DIR, bench_steps=None, bench_updates=None, bench_macs=None,
           key_file=None):
    """``tvcfdi_m7.elf`` for ``qemu-system-arm -M mps2-an500``; ``bench_steps``:
    the benchmark build (N steps on synthetic inputs, then semihosting exit);
    ``bench_updates``: with it, also M coefficient updates (benchmarks/bench_update.py);
    ``bench_macs``: also M MAC checks of a secured parameter frame (benchmarks/bench_auth.py)."""
    srcs = _sources(model, config, fdi_dir, key_file)
    m7 = FIRMWARE / "m7"
    own = [m7 / "startup.c", m7 / "uart.c", m7 / "main.c"]
    bench = [f"-DM7_BENCH={int(bench_steps)}"] if bench_steps is not None else []
    bench += [f"-DM7_BENCH_UPDATES={int(bench_updates)}"] if bench_updates is not None else []
    bench += [f"-DM7_BENCH_MACS={int(bench_macs)}"] if bench_macs is not None else []
    return _cached("tvcfdi_m7.elf", srcs, own + [m7 / "uart.h", m7 / "link.ld"], lambda d, out: [
        "arm-none-eabi-gcc", *M7, *_defs(model), KEY_DEFINE, *bench, "-I", str(d), "-I", str(m7), *M7_LINK,
        "-Wl,-Map," + str(out) + ".map", "-o", str(out), *_c_files(srcs, d), *map(str, own), "-lm"])


def m7_size(elf):
    """``{"text", "data", "bss"}`` bytes of an ELF (arm-none-eabi-size)."""
    out = subprocess.run(["arm-none-eabi-size", str(elf)], capture_output=True, text=True, check=True).stdout
    text, data, bss = (int(v) for v in out.splitlines()[1].split()[:3])
    return {"text": text, "data": data, "bss": bss}


def generated_files(config=None):
    """The committed frame files (generated/fly_safe_frames/): DBC, codec, node."""
    return render(load_config(config).required("frames"), FDI_PREFIX)


FRAMES_DIR = ROOT / "generated" / "fly_safe_frames"


def regenerate(out=FRAMES_DIR, config=None):
    return write(generated_files(config), out)
