"""``generate-firmware``: configuration -> verified C for the Teensy 4.1.

    generate-firmware [--config FILE] [--out DIR]

1. design (:func:`codegen.design.design_firmware`) and render
   (:func:`codegen.emit.render`) into a temporary directory beside ``DIR``;
2. build the host shared library with gcc (``-ffp-contract=off``) and, when
   ``arm-none-eabi-gcc`` is installed, the Cortex-M7 object (sizes from
   ``arm-none-eabi-size``);
3. run the equivalence check (:mod:`sim_harness.equivalence`) on the three
   experiments and the Section 6.3 faults: C bit-identical to the float32
   reference, float32 within 1 % of each threshold of float64;
4. write the report and only then replace ``DIR`` (rename); a failure at
   any step leaves the previous ``DIR`` untouched and exits nonzero.

Everything is callable from Python: :func:`generate` returns the summary.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from .cli import entry_point
from .config import ConfigError, load_config
from .discretize import DiscretizationError, rounding_report
from .emit import FLAGS, _units, render, write

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_OUT = ROOT / "generated" / "fly_safe"
#: float32 vs float64 residual difference allowed, as a fraction of the threshold
ACCURACY_LIMIT = 0.01


class FirmwareError(RuntimeError):
    """A generation step failed (build, equivalence); the message says which."""


@dataclass
class Summary:
    design: object
    files: dict
    out: Path
    m7_size: dict | None
    state_size_m7: int | None
    cases: list = field(default_factory=list)

    @property
    def bit_exact(self):
        return all(c.bit_exact for c in self.cases)

    @property
    def worst_f32_f64(self):
        return max((c.worst_f32_f64 for c in self.cases), default=0.0)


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


def _report_vars(summary):
    d = summary.design
    def rounding_row(name, section):
        rep = rounding_report(section, d.sample_time)
        dc = max((v for v in rep.dc_gain_rel.values() if v == v), default=0.0)
        return {"name": name, "pole_dz": f"{rep.pole_dz:.2g}", "pole_ds": f"{rep.pole_ds:.2g}",
                "zero_dz": f"{max(rep.zero_dz.values()):.2g}", "dc": f"{dc:.2g}"}

    rounding = []
    for ax in d.axes:
        rounding += [rounding_row(f"{ax.name}.{sec.name}", sec) for b in ax.banks for sec in b.sections]
        rounding += [rounding_row(f"{ax.name}.{x.name}", x.section) for x in ax.chain.derived]
    cases = [{"name": c.name, "samples": c.samples, "bit_exact": "yes" if c.bit_exact else "NO",
              "worst": f"{100 * c.worst_f32_f64:.2g}",
              "events": "; ".join(f"{k}: " + ", ".join(f"{lab} @{t:g} s" for t, lab in ev)
                                  for k, ev in c.events.items() if len(ev) > 2)}
             for c in summary.cases]
    per_res = {}
    for c in summary.cases:
        for k, v in c.f32_f64.items():
            per_res[k] = max(per_res.get(k, 0.0), v)
    return {"rounding": rounding, "cases": cases,
            "per_residual": [{"name": k, "pct": f"{100 * v:.2g}"} for k, v in per_res.items()],
            "m7": summary.m7_size, "m7_state": summary.state_size_m7,
            "limit_pct": f"{100 * ACCURACY_LIMIT:g}",
            "thresholds": [{"name": f"{ax.name}.{s.name}", "threshold": f"{lim.threshold:g}",
                            "persistence": lim.persistence, "order": o,
                            "route": ", ".join(ax.chain.routes[s.name])}
                           for ax in d.axes for b in ax.banks
                           for s, lim, o in zip(b.sections, b.limits, b.orders)],
            "tables": [{"name": f"{b.name}", "residuals": b.logic.residuals,
                        "rows": [{"fault": f, "must": [int(m >> i & 1) for i in range(len(b.logic.residuals))]}
                                 for f, m in zip(b.logic.faults, b.logic.must)]}
                       for b in d.axes[0].banks]}


def generate(config_path=None, out=DEFAULT_OUT, cases=None, log=print):
    """Design, render, build, verify, then replace ``out``. Returns a :class:`Summary`."""
    from sim_harness.device import FirmwareLibrary
    from sim_harness.equivalence import DEFAULT_CASES, run_cases

    from .design import design_firmware
    from .tvc_models import fly_safe_banks

    config = load_config(config_path)
    banks = fly_safe_banks(config)
    design = design_firmware(config, banks=banks)
    units = _units(banks)
    cfg_name = config_name(config)
    files = render(design, cfg_name, units)
    prefix = next(n for n in files if n.endswith(".c") and not n.endswith("_replay.c"))[:-2]
    with staged_output(out) as tmp:
        write(files, tmp)
        log(f"rendered {len(files)} files; building")
        lib = build_host(tmp, prefix)
        m7, state = build_m7(tmp, prefix)
        summary = Summary(design, files, Path(out).resolve(), m7, state)
        log("equivalence check: C vs float32 reference vs float64 on simulated runs")
        summary.cases = run_cases(design, FirmwareLibrary(lib, design, prefix),
                                  DEFAULT_CASES if cases is None else cases, config=config.path)
        bad = [c.name for c in summary.cases if not c.bit_exact]
        if bad:
            raise FirmwareError(f"C and float32 reference differ on {bad} "
                                f"(first sample {[c.first_mismatch for c in summary.cases if not c.bit_exact]})")
        if summary.worst_f32_f64 >= ACCURACY_LIMIT:
            raise FirmwareError(f"float32 vs float64 residual difference {100 * summary.worst_f32_f64:.3g} % "
                                f"of a threshold exceeds {100 * ACCURACY_LIMIT:g} %")
        files = render(design, cfg_name, units, report=_report_vars(summary))
        (tmp / "report.md").write_text(files["report.md"])
        summary.files = files
    return summary


def config_name(config):
    """The configuration's path as the generated files cite it (repo-relative if inside)."""
    try:
        return str(Path(config.path).resolve().relative_to(ROOT))
    except ValueError:
        return Path(config.path).name


@contextlib.contextmanager
def staged_output(out):
    """A temporary directory beside ``out`` that replaces ``out`` only if the
    block succeeds; on any failure it is removed and ``out`` stays as it was."""
    out = Path(out).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        yield tmp
        _replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _replace(new, out):
    """Move ``new`` to ``out``, the old ``out`` (if any) aside first, then drop it."""
    old = None
    if out.exists():
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        os.replace(out, old)
    os.replace(new, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def format_summary(s):
    d = s.design
    lines = [f"generate-firmware: {d.name}, {len(d.axes)} axes, {d.sample_rate_hz:g} Hz, digest {d.digest[:16]}"]
    for ax in d.axes:
        for b in ax.banks:
            lines.append(f"  {ax.name}/{b.name}: " + ", ".join(
                f"{sec.name} (order {o}, {', '.join(ax.chain.routes[sec.name])})"
                for sec, o in zip(b.sections, b.orders)))
        lines.append(f"  {ax.name} preprocessing: " + ", ".join(f"{x.name} = {x.role}({x.source})"
                                                             for x in ax.chain.derived))
    if s.m7_size:
        m = s.m7_size
        lines.append(f"  Cortex-M7 object: text {m['text']} B, data {m['data']} B, bss {m['bss']} B; "
                     f"state {s.state_size_m7} B")
        if m.get("update"):
            u = m["update"]
            lines.append(f"  Cortex-M7 parameter-update object: text {u['text']} B, data {u['data']} B, "
                         f"bss {u['bss']} B")
    else:
        lines.append("  Cortex-M7 object: not built (arm-none-eabi-gcc not installed)")
    for c in s.cases:
        lines.append(f"  {c.name:<32} {c.samples:>7} samples  bit-exact {'yes' if c.bit_exact else 'NO '}  "
                     f"float32 vs float64 max {100 * c.worst_f32_f64:.2g} % of threshold")
    lines.append(f"  equivalence: {'PASS' if s.bit_exact else 'FAIL'}; worst float32 vs float64 "
                 f"{100 * s.worst_f32_f64:.2g} % of a threshold (limit {100 * ACCURACY_LIMIT:g} %)")
    lines.append(f"  wrote {s.out}")
    return "\n".join(lines)


@entry_point("generate-firmware")
def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="generate-firmware",
        description="Generate, build and verify the float32 C FDI (and its Teensy 4.1 sketch) "
                    "from a bench configuration.")
    parser.add_argument("--config", help="bench configuration TOML (default: configs/fly_safe.toml)")
    parser.add_argument("--out", default=None, help="output directory (default: generated/fly_safe, "
                        "generated/fly_safe_q31 with --arith q31)")
    parser.add_argument("--arith", choices=("float32", "q31", "q15"), default="float32",
                        help="arithmetic of the generated C (default float32; q31: docs/fixedpoint.md)")
    args = parser.parse_args(argv)
    fmt = format_summary
    try:
        if args.arith == "float32":
            summary = generate(args.config, args.out or DEFAULT_OUT, log=lambda m: print(m, file=sys.stderr))
        else:
            from .firmware_fixed import DEFAULT_OUT_Q31, format_fixed_summary, generate_fixed
            summary = generate_fixed(args.config, args.out or DEFAULT_OUT_Q31, arith=args.arith,
                                     log=lambda m: print(m, file=sys.stderr))
            fmt = format_fixed_summary
    except (ConfigError, DiscretizationError) as exc:
        print(f"generate-firmware: configuration error: {exc}", file=sys.stderr)
        return 2
    except (FirmwareError, ValueError, OSError) as exc:
        print(f"generate-firmware: error: {exc}\n(previous output left in place)", file=sys.stderr)
        return 1
    print(fmt(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
