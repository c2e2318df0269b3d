"""Build generated C: the host shared library (gcc, the Makefile's flags),
the Cortex-M7 object and its sizes (arm-none-eabi, when installed). The
output directory itself is :mod:`codegen.c.output`'s."""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

from codegen.c.build_rules import FLAGS

ROOT = Path(__file__).resolve().parents[2]


class FirmwareError(RuntimeError):
    """A generation step failed (build, equivalence); the message says which."""


def _run(cmd, what):
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise FirmwareError(f"{what} failed:\n$ {' '.join(cmd)}\n{res.stdout}{res.stderr}")
    return res.stdout


def build_host(src_dir, prefix, build_dir=None, cc=None):
    """``lib<prefix>.so`` with the Makefile's host flags; returns its path."""
    build_dir = Path(build_dir or Path(src_dir) / "build")
    build_dir.mkdir(parents=True, exist_ok=True)
    cc = cc or os.environ.get("CC", "gcc")
    if shutil.which(cc) is None:
        raise FirmwareError(f"C compiler {cc!r} not found (apt-get install gcc)")
    lib = build_dir / f"lib{prefix}.so"
    _run([cc, *FLAGS["strict"], *FLAGS["host"], "-fPIC", "-shared", "-o", str(lib),
          *(str(p) for p in _sources(src_dir, prefix))], "host build")
    return lib


def _sources(src_dir, prefix):
    """The FDI's C file and, when generated, its on-target parameter update."""
    main, update = Path(src_dir) / f"{prefix}.c", Path(src_dir) / f"{prefix}_update.c"
    return [main, update] if update.exists() else [main]


def arm_toolchain():
    """``(gcc, size)`` of arm-none-eabi, or None when not installed."""
    gcc, size = shutil.which("arm-none-eabi-gcc"), shutil.which("arm-none-eabi-size")
    return (gcc, size) if gcc and size else None


def _size(size_tool, obj):
    lines = _run([size_tool, str(obj)], "arm-none-eabi-size").splitlines()
    text, data, bss = (int(v) for v in lines[1].split()[:3])
    return {"text": text, "data": data, "bss": bss}


def build_m7(src_dir, prefix, build_dir=None):
    """Cortex-M7 object of the FDI and a probe holding one state instance:
    ``(sizes of the FDI object, bytes of the state)``, or ``(None, None)``."""
    tools = arm_toolchain()
    if tools is None:
        return None, None
    gcc, size = tools
    build_dir = Path(build_dir or Path(src_dir) / "build")
    build_dir.mkdir(parents=True, exist_ok=True)
    obj = build_dir / f"{prefix}_m7.o"
    _run([gcc, *FLAGS["strict"], *FLAGS["m7"], "-c", "-o", str(obj), str(Path(src_dir) / f"{prefix}.c")],
         "Cortex-M7 build")
    probe = build_dir / "state_probe.c"
    probe.write_text(f'#include "{prefix}.h"\n{prefix}_t fdi_state_probe;\n')
    pobj = build_dir / "state_probe_m7.o"
    _run([gcc, *FLAGS["strict"], *FLAGS["m7"], "-I", str(src_dir), "-c", "-o", str(pobj), str(probe)],
         "Cortex-M7 state probe")
    sizes = _size(size, obj)
    update = Path(src_dir) / f"{prefix}_update.c"
    if update.exists():
        uobj = build_dir / f"{prefix}_update_m7.o"
        _run([gcc, *FLAGS["strict"], *FLAGS["m7"], "-I", str(src_dir), "-c", "-o", str(uobj), str(update)],
             "Cortex-M7 build of the parameter update")
        sizes["update"] = _size(size, uobj)
    return sizes, _size(size, pobj)["bss"]


def config_name(config):
    """The configuration's path as the generated files cite it (repo-relative if inside)."""
    try:
        return str(Path(config.path).resolve().relative_to(ROOT))
    except ValueError:
        return Path(config.path).name
