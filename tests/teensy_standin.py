"""Build and feed the generated Teensy sketch against the stand-ins of
tests/stubs/teensy (README.md there): the Cortex-M7 link and the host
program in simulated time, with its stimulus made from the bench twin."""
from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np

from codegen.c.build_rules import FLAGS
from sim_harness.verify.transports.faultport import checksum

STANDINS = Path(__file__).resolve().parent / "stubs" / "teensy"
CXX_FLAGS = ["-x", "c++", "-std=gnu++17", "-Wall", "-Wextra", "-Werror", "-fno-exceptions", "-fno-rtti",
             "-fno-threadsafe-statics"]
M7_CPU = [f for f in FLAGS["m7"] if f not in ("-ffp-contract=off",)]


def _run(cmd):
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
    if proc.returncode != 0 or proc.stderr:
        raise AssertionError(f"{' '.join(map(str, cmd))}\n{proc.stderr}")


def sketch_sources(sketch):
    sketch = Path(sketch)
    return sorted(sketch.glob("*.c")), [sketch / f"{sketch.name}.ino", *sorted(sketch.glob("*.cpp"))]


def build(sketch, out, key_header, target="host"):
    """Compile and link the sketch folder with the stand-ins: ``target``
    "m7" (arm-none-eabi, newlib nano + nosys) or "host" (gcc/g++, the
    simulated-time program). Returns the program or ELF path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    c_files, cxx_files = sketch_sources(sketch)
    cc, cxx = ("arm-none-eabi-gcc", "arm-none-eabi-g++") if target == "m7" else ("gcc", "g++")
    cpu = M7_CPU if target == "m7" else ["-O2"]
    key = f'-DTVCFDI_KEY_HEADER="{key_header}"'
    objs = []
    for c in c_files:
        objs.append(out / f"{c.name}.o")
        _run([cc, *FLAGS["strict"], "-ffp-contract=off", *cpu, key, "-I", sketch, "-c", "-o", objs[-1], c])
    standin = STANDINS / ("teensy_m7.cpp" if target == "m7" else "teensy_host.cpp")
    for c in [*cxx_files, standin]:
        objs.append(out / f"{c.name}.o")
        _run([cxx, *CXX_FLAGS, *cpu, "-I", STANDINS, "-I", sketch, "-c", "-o", objs[-1], c])
    prog = out / (f"{Path(sketch).name}.elf" if target == "m7" else Path(sketch).name)
    link = ([cxx, *M7_CPU, "--specs=nano.specs", "--specs=nosys.specs", "-Wl,--gc-sections"] if target == "m7"
            else [cxx])
    _run([*link, "-o", prog, *objs, "-lm"])
    return prog


def write_stimulus(path, analog, encoders, digital):
    """The stand-in's stimulus file: ``analog`` [(pin, codes)], ``encoders``
    [counts] (construction order), ``digital`` [(pin, levels)], one value per
    timer call."""
    cols = [np.asarray(v, np.int64) for _, v in analog] + [np.asarray(v, np.int64) for v in encoders] \
        + [np.asarray(v, np.int64) for _, v in digital]
    n = len(cols[0]) if cols else 0
    head = [0x31545354, len(analog), len(encoders), len(digital), n, *[p for p, _ in analog], *[p for p, _ in digital]]
    rows = np.column_stack(cols).astype("<i4") if cols else np.zeros((n, 0), "<i4")
    with open(path, "wb") as fh:
        fh.write(np.asarray(head, "<i4").tobytes())
        fh.write(rows.tobytes())
    return path


def write_script(path, lines):
    """A timed port script: [(t s, text)]."""
    Path(path).write_text("".join(f"{int(round(t * 1e6))} {text}\n" for t, text in lines))
    return path


def bench_stimulus(log, wiring, axes, path):
    """The stimulus of the bench twin's ``log`` for a sketch wired as
    ``wiring`` (:class:`codegen.c.sketch.Wiring`): every analog reading as the
    ADC code whose conversion is nearest the twin's value (clipped to the
    ADC), the encoder counts, the switches (closed = LOW)."""
    full = (1 << wiring.adc_bits) - 1
    analog, encoders = [], []
    for name, rd in wiring.readings.items():
        for k, axis in enumerate(axes):
            if rd.kind == "analog":
                x = np.asarray(log[f"{axis}.{rd.log_column or name}"], float)
                analog.append((rd.pins[k], np.clip(np.rint((x - rd.offset) / rd.scale), 0, full)))
    for name, rd in wiring.readings.items():
        if rd.kind == "encoder":
            encoders = [np.asarray(log[f"{axis}.{rd.count_column}"], np.int64) for axis in axes]
    digital = [(pins[k], np.where(np.asarray(log[f"{axis}.{sw}"], bool), 0, 1))
               for sw, pins in wiring.switches for k, axis in enumerate(axes)]
    return write_stimulus(path, analog, encoders, digital)


def imu_script(log, wiring, axes):
    """[(t, "B v0 v1*HH")]: an IMU line at each row where the twin's IMU
    reading changes (its own rate and latency), the values as float32 text."""
    name, rd = next((n, r) for n, r in wiring.readings.items() if r.kind == "imu")
    t = np.asarray(log["time"])
    cols = np.column_stack([np.asarray(log[f"{a}.{rd.log_column or name}"], np.float32) for a in axes])
    change = np.flatnonzero(np.r_[True, np.any(cols[1:] != cols[:-1], axis=1)])
    lines = []
    for i in change:
        text = "B " + " ".join(repr(float(v)) for v in cols[i])
        lines.append((t[i], f"{text}*{checksum(text)}"))
    return lines
