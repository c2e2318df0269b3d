"""The Teensy 4.1 bench sketch (docs/sketch.md): a sketch folder
``sketch/<name>/`` that Arduino builds as it is, holding

* ``<name>.ino`` - an IntervalTimer every record period (500 us or the FDI's
  period if shorter): read the bench (hooks), apply the virtual faults, step
  the FDI every ``records_per_step`` records, push one SD record; ``loop()``
  runs the frame node on USB serial (bench telemetry, or link mode for
  ``tvcfdi verify --port``), the fault port and the SD writer;
* the FDI (``fdi_<name>.[ch]``, its update), the frame node (``tvcfdi_node``,
  ``tvcfdi_frames``, ``tvcfdi_auth``), the SD log writer (``tvcfdi_sdlog``),
  the line protocols of the fault and IMU ports (``tvcfdi_ports``), the hook
  contract (``tvcfdi_bench.h``) and the bench's hooks (``bench_hooks.cpp``).

A bench is described by a :class:`Wiring`: how each raw reading is read
(analog pin and scale, quadrature encoder, a value received on the IMU port,
or a user hook), the digital inputs it logs, the fault channels. Fly Safe's
is :func:`codegen.apps.fly_safe.fly_safe_wiring`; :func:`generic_wiring`
gives every reading a weak hook returning NaN (the FDI then reports the
reading invalid until the user defines the hook).

The SD layout (:func:`log_fields`) is plain data the composition also hands
to the twin's writer (:mod:`sim_harness.sim.sdlog`), so both write the same
format.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from codegen.c.common import environment
from codegen.c.frame_layer import render as render_frames
from codegen.c.float32 import c_float, c_identifier

#: SD record period the paper's bench logs at (Section 6.1.2)
LOG_PERIOD_US = 500
#: bytes of the sketch's RAM ring buffer between the timer and the SD card
RING_BYTES = 256 * 1024
KINDS = ("analog", "encoder", "imu", "hook")


@dataclass(frozen=True)
class Reading:
    """How the sketch gets one raw reading on the bench.

    ``analog``: ``analogRead(pins[axis])``, SI = code * ``scale`` + ``offset``;
    ``encoder``: a quadrature encoder on ``pins[axis] = (A, B)`` (the Encoder
    library), SI = counts * ``scale``, the counts logged as ``<axis>.<count_column>``;
    ``imu``: the latest value received on the IMU port (docs/sketch.md);
    ``hook``: the user's ``fdi_read_<name>(axis)`` (weak default: NaN).
    ``log_column``: the reading's column in logs (default its name)."""

    kind: str = "hook"
    pins: tuple = ()
    scale: float = 1.0
    offset: float = 0.0
    log_column: str = ""
    count_column: str = "counts"


@dataclass(frozen=True)
class Wiring:
    """A bench's sketch wiring: ``readings`` {raw input: :class:`Reading`}
    (missing ones are hooks), ``switches`` [(log column, pin per axis)]
    logged as bool, ``fault_channels`` [(channel, raw input it alters)]
    (default: one per raw input), the ports and the ADC resolution."""

    readings: dict = field(default_factory=dict)
    switches: tuple = ()
    fault_channels: tuple = ()
    fault_port: str = "Serial1"
    fault_baud: int = 115200
    imu_port: str = "Serial2"
    imu_baud: int = 115200
    adc_bits: int = 12
    usb_baud: int = 115200

    def reading(self, name):
        return self.readings.get(name, Reading())


def generic_wiring():
    """Every reading a user hook, a fault channel per reading, no switches."""
    return Wiring()


def timing(period_us):
    """``(record period us, records per FDI step)``: records at
    :data:`LOG_PERIOD_US` when the FDI period is a whole multiple of it,
    else one record per step."""
    if period_us >= LOG_PERIOD_US and period_us % LOG_PERIOD_US == 0:
        return LOG_PERIOD_US, period_us // LOG_PERIOD_US
    return period_us, 1


def _channels(ctx, wiring):
    names = [r["name"] for r in ctx["raw_inputs"]]
    chans = wiring.fault_channels or tuple((n, n) for n in names)
    for ch, target in chans:
        if target not in names:
            raise ValueError(f"fault channel {ch}: alters {target!r}, not a raw reading ({names})")
    return [{"name": ch, "target": names.index(target), "TARGET": f"{ctx['PREFIX']}_IN_{c_identifier(target).upper()}"}
            for ch, target in chans]


def log_fields(ctx, wiring):
    """The SD record's values after its head, as plain dicts (name, unit,
    type, scale, offset, c: the C expression of the value in the sketch's
    sample ``s``): per axis the raw readings, encoder counts and switches,
    then the fault channels' deviations, the residuals and the status words."""
    p = ctx["PREFIX"]
    out = []
    chans = _channels(ctx, wiring)
    res_units = [r["unit"] if r["unit"] != "residual units" else "" for r in ctx["residuals"]]
    for k, ax in enumerate(ctx["axes"]):
        a = ax["name"]
        for j, r in enumerate(ctx["raw_inputs"]):
            rd = wiring.reading(r["name"])
            out.append({"name": f"{a}.{rd.log_column or r['name']}", "unit": r["unit"], "type": "f32",
                        "c": f"s->raw[{k}u * {p}_N_RAW + {p}_{r['id']}]"})
        for j, r in enumerate(ctx["raw_inputs"]):
            rd = wiring.reading(r["name"])
            if rd.kind == "encoder":
                out.append({"name": f"{a}.{rd.count_column}", "unit": "count", "type": "i32",
                            "c": f"s->counts[{k}u]"})
        for i, (name, _) in enumerate(wiring.switches):
            out.append({"name": f"{a}.{name}", "unit": "bool", "type": "u8", "c": f"s->switches[{k}u][{i}u]"})
        for i, ch in enumerate(chans):
            unit = ctx["raw_inputs"][ch["target"]]["unit"]
            out.append({"name": f"{a}.fault.{ch['name']}", "unit": unit, "type": "f32",
                        "c": f"s->fault[{k}u * TF_N_FAULT_CHANNELS + {i}u]"})
        for i, r in enumerate(ctx["residuals"]):
            out.append({"name": f"{a}.{r['name']}", "unit": res_units[i], "type": "f32",
                        "c": f"s->res[{k}u * {p}_N_RESIDUALS + {p}_{r['id']}]"})
        for b in ctx["banks"]:
            out.append({"name": f"{a}.status_{b['name']}", "unit": "", "type": "u32",
                        "c": f"s->status[{k}u * {p}_N_BANKS + {p}_{b['id']}]"})
    for f in out:
        f.setdefault("scale", 1.0)
        f.setdefault("offset", 0.0)
        if len(f["name"]) > 95 or len(f["unit"]) > 15:
            raise ValueError(f"SD log column {f['name']!r} ({f['unit']}): at most 95 characters, its unit 15 "
                             "(docs/sd-log.md)")
    return out


def _crc32_table():
    table = []
    for n in range(256):
        c = n
        for _ in range(8):
            c = (c >> 1) ^ 0xEDB88320 if c & 1 else c >> 1
        table.append(c)
    return table


_TYPE_CODES = {"f32": 1, "u32": 2, "i32": 3, "u8": 4}
_TYPE_BYTES = {"f32": 4, "u32": 4, "i32": 4, "u8": 1}


def sketch_context(ctx, wiring, frames_spec):
    """Template variables of the sketch: the emitter's ``ctx`` plus the wiring,
    the SD layout and the ports."""
    period, per_step = timing(ctx["period_us"])
    readings = []
    for r in ctx["raw_inputs"]:
        rd = wiring.reading(r["name"])
        if rd.kind not in KINDS:
            raise ValueError(f"reading {r['name']}: kind {rd.kind!r}, not one of {KINDS}")
        n_pins = {"analog": 1, "encoder": 2}.get(rd.kind, 0)
        if n_pins and len(rd.pins) != len(ctx["axes"]):
            raise ValueError(f"reading {r['name']}: {len(rd.pins)} pin entries for {len(ctx['axes'])} axes")
        readings.append(dict(r, kind=rd.kind, scale=c_float(rd.scale), offset=c_float(rd.offset),
                             scale_text="%.9g" % rd.scale, offset_text="%.9g" % rd.offset,
                             pins=[", ".join(str(p) for p in (pin if isinstance(pin, tuple) else (pin,)))
                                   for pin in rd.pins]))
    fields = log_fields(ctx, wiring)
    for f in fields:
        f["code"] = _TYPE_CODES[f["type"]]
        f["bytes"] = _TYPE_BYTES[f["type"]]
    record = 12 + sum(f["bytes"] for f in fields) + 4
    n_fields = len(fields)
    header = -(-(8 + 2 * 4 + 4 + 2 * 2 + 48 + 64 + 64 + n_fields * 136 + 4) // 512) * 512
    if len(ctx["name"]) > 47 or len(",".join(a["name"] for a in ctx["axes"])) > 63:
        raise ValueError(f"design {ctx['name']}: the SD log header holds a name of 47 characters and axis "
                         "names of 63 in all (docs/sd-log.md)")
    encoders = [r for r in readings if r["kind"] == "encoder"]
    if len(encoders) > 1:
        raise ValueError("the sketch logs one encoder per axis; give the other readings hooks")
    return dict(
        ctx, wiring=wiring, readings=readings, fields=fields, field_types=sorted({f['type'] for f in fields}), record_bytes=record, header_bytes=header,
        log_period_us=period, log_period_s=c_float(period * 1e-6), records_per_step=per_step, fault_channels=_channels(ctx, wiring),
        switches=[{"name": n, "NAME": c_identifier(n).upper(), "pins": ", ".join(map(str, pins))}
                  for n, pins in wiring.switches],
        encoder=encoders[0] if encoders else None, imu=[r for r in readings if r["kind"] == "imu"],
        analog=[r for r in readings if r["kind"] == "analog"], ring_bytes=RING_BYTES,
        crc32_table=[f"0x{v:08X}u" for v in _crc32_table()], axis_names=",".join(a["name"] for a in ctx["axes"]),
        frames=frames_spec, sketch_name=c_identifier(ctx["name"]).lower(),
        nan_hooks=[r for r in readings if r["kind"] == "hook"], two_pi=c_float(2 * math.pi))


SOURCES = ("tvcfdi_sdlog.h", "tvcfdi_sdlog.c", "tvcfdi_ports.h", "tvcfdi_ports.c", "tvcfdi_bench.h",
           "bench_hooks.cpp")


def render_sketch(ctx, wiring, frames_spec, fdi_files, frame_files):
    """``{"sketch/<name>/<file>": text}``: the sketch folder. ``fdi_files``:
    the FDI sources ({name: text}, copied in), ``frame_files``: the frame
    node's (:func:`codegen.c.frame_layer.render`; the DBC is left out)."""
    env = environment()
    sk = sketch_context(ctx, wiring, frames_spec)
    name = sk["sketch_name"]
    folder = f"sketch/{name}/"
    out = {folder + f"{name}.ino": env.get_template("sketch/sketch.ino.j2").render(sk)}
    for src in SOURCES:
        out[folder + src] = env.get_template(f"sketch/{src}.j2").render(sk)
    for fname, text in sorted(fdi_files.items()):
        out[folder + fname] = text
    for fname, text in sorted(frame_files.items()):
        if fname.endswith((".c", ".h")):
            out[folder + fname] = text
    return out


def frames_for(ctx, base):
    """The frame specification of a generated FDI: its axes, readings,
    residuals and banks on the layout (ids, CRCs, lanes, authentication) of
    ``base`` (a :class:`~codegen.config.frames.FrameSpec`), the serial
    payload raised to what its frames need."""
    spec = dataclasses.replace(
        base, name=ctx["name"], axes=tuple(a["name"] for a in ctx["axes"]),
        inputs=tuple(r["name"] for r in ctx["raw_inputs"]), units=tuple(r["unit"] for r in ctx["raw_inputs"]),
        residuals=tuple(r["name"] for r in ctx["residuals"]), banks=tuple(b["name"] for b in ctx["banks"]))
    need = max(base.max_payload, spec.sample_payload, spec.output_payload)
    return dataclasses.replace(spec, max_payload=need)


def sketch_app(frames, wiring=None):
    """``app_files`` of :func:`codegen.c.float32.render`: the sketch folder
    with the frame node of ``frames`` (a FrameSpec, or a function of the
    template variables giving one) and ``wiring`` (default :func:`generic_wiring`)."""
    def app_files(ctx, env, files):
        spec = frames(ctx) if callable(frames) else frames
        fdi = {n: t for n, t in files.items() if n.endswith((".c", ".h")) and not n.endswith("_replay.c")}
        update = f"{ctx['prefix']}_update.h" in files
        return render_sketch(ctx, wiring or generic_wiring(), spec, fdi, render_frames(spec, ctx["prefix"], update))
    return app_files
