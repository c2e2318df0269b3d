"""The bench twin's runs as the Teensy sketch's SD log (docs/sd-log.md):
the same layout the generated sketch writes (:func:`codegen.c.sketch.log_fields`
of the Fly Safe wiring), the FDI outputs from the float32 reference of the
generated design (bit-identical to the C), written by
:func:`sim_harness.sim.sdlog.write_sd_log`. ``tvcfdi simulate --format teensy``.
"""
from __future__ import annotations

import numpy as np

from codegen.apps.fly_safe import fly_safe_banks, fly_safe_wiring
from codegen.c.float32 import context, signal_units
from codegen.discrete.design import design_firmware
from codegen.c.sketch import log_fields, timing
from sim_harness.sim.sdlog import FLAG_STEP, Field, write_sd_log
from sim_harness.verify.reference import firmware_inputs, run_float32


def twin_columns(design, wiring, log, units=None):
    """``(fields, columns, flags, period_us, records_per_step)`` of a twin log
    in the sketch's SD layout: readings at every row, FDI outputs on the
    tick rows and held between (as the sketch logs them), each fault
    channel's deviation from the twin's ground truth (0 where it has none);
    ``units``: {signal: (unit, description)} of the design's banks."""
    ctx = context(design, units=units)
    period, per_step = timing(ctx["period_us"])
    if abs(log.meta.get("log_period_s", period * 1e-6) - period * 1e-6) > 1e-12:
        raise ValueError(f"the log's rows are {log.meta['log_period_s']} s apart; the SD log's are {period} us")
    fields = [Field(f["name"], f["unit"], f["type"], f["scale"], f["offset"]) for f in log_fields(ctx, wiring)]
    tick = np.asarray(log["tick"], bool)
    ref = run_float32(design, firmware_inputs(design, log))
    held = np.maximum(np.cumsum(tick) - 1, 0)
    outputs = {f"{a}.{r}": ref.residuals[held, k] for k, (a, _, r) in enumerate(design.residuals)}
    outputs.update({f"{a}.status_{b}": ref.status[held, k] for k, (a, b) in enumerate(design.banks)})
    cols = {}
    for f in fields:
        if f.name in outputs:
            cols[f.name] = outputs[f.name]
        elif ".fault." in f.name:
            cols[f.name] = np.asarray(log[f.name], float) if f.name in log else np.zeros(len(log))
        else:
            cols[f.name] = log[f.name]
    flags = np.where(tick, FLAG_STEP, 0)
    return fields, cols, flags, period, per_step


def write_twin_sd_log(path, log, config):
    """Write the twin's ``log`` as the Fly Safe sketch's SD log; the path."""
    banks = fly_safe_banks(config)
    design = design_firmware(config, banks)
    fields, cols, flags, period, per_step = twin_columns(design, fly_safe_wiring(config, len(design.axes)), log,
                                                         signal_units(banks))
    return write_sd_log(path, cols, fields, period, per_step, flags=flags, name=design.name, digest=design.digest,
                        axes=tuple(a.name for a in design.axes))
