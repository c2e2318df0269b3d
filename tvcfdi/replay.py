"""``tvcfdi replay LOG --firmware DIR --out OUT``: the generated C over a
recorded log, through its host library, bit-exact as in verification.

1. the firmware: ``DIR`` is a ``generate-firmware`` or ``tvcfdi generate``
   output. Its design is derived again from what it was generated from (the
   bench configuration ``--config``; for a model, ``--model``, ``--spec`` and
   the options ``generate`` took) and must hash to ``DIR/design.json`` and
   match the library's digest; the library is ``DIR/build/lib<prefix>.so``,
   else built from ``DIR``'s C into a temporary directory;
2. the log, in any format :mod:`tvcfdi.logs` reads: the FDI's raw readings
   ``<axis>.<reading>`` (the twin's names, :data:`~sim_harness.verify.reference.LOG_COLUMNS`,
   else the design's input name), one row per FDI step: the twin's tick
   rows, or rows every ``k`` log periods when the log is ``k`` times faster
   than the FDI (a log slower than the FDI, or not a whole multiple, is refused);
3. the C (float32, or q31 through its integer codes) gives residuals, status
   words and, for adaptive thresholds, the traces it compared with (bit-exact
   from the C's chain signals);
4. ``OUT`` (new, empty or written by this command, :mod:`codegen.c.output`):
   ``residuals.parquet``, ``thresholds.parquet``, ``status.parquet`` (one
   column per residual or bank, ``time`` first, unit and description in the
   schema), ``verdicts.parquet`` (one row per change of a bank's verdict),
   ``figures/`` (each bank's residuals over thresholds and its verdict band,
   the fault windows shaded; the twin's signal figures too for a twin log);
   with injected-fault annotations (``meta["faults"]``, the twin's), the
   campaign metrics of the run (:func:`tvcfdi.campaign.metrics.evaluate_run`)
   in ``metrics.json``; a log that carries the device's own outputs (a CAN
   log's ``FDI_OUTPUT`` frames) is compared with the replay bit for bit.
"""
from __future__ import annotations

import hashlib
import json
import math
import sys
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from codegen.apps.fly_safe import fly_safe_design
from codegen.c.build import FirmwareError, build_host
from codegen.c.output import check_writable, staged_output
from codegen.config import load_config
from tvcfdi.backends import backend
from sim_harness.sim.errors import LogError
from sim_harness.sim.faults import Fault
from sim_harness.verify.device import DeviceError
from sim_harness.verify.reference import LOG_COLUMNS
from tvcfdi.campaign.execution import Firmware, evaluator
from tvcfdi.campaign.metrics import bank_views, evaluate_run
from tvcfdi.fdi_run import FdiRun
from tvcfdi.logs import add_arguments as add_log_arguments
from tvcfdi.logs import read_log
from tvcfdi.model_firmware import prepare_model

TOOL = "tvcfdi replay"
#: relative tolerance on the log's row period against a whole fraction of the FDI period
PERIOD_TOLERANCE = 0.02


class ReplayError(ValueError):
    """The firmware directory, the design or the log cannot be replayed; the message says where."""


@dataclass
class LoadedFirmware:
    firmware: Firmware
    directory: Path
    build: object = None        # the temporary build directory, kept alive while in use


def _prefix(directory):
    main = [p.stem for p in directory.glob("fdi_*.c") if not p.stem.endswith(("_replay", "_update"))]
    if len(main) != 1:
        raise ReplayError(f"--firmware {directory}: expected one generated fdi_<name>.c, found "
                          f"{sorted(main) or 'none'} (give a generate-firmware or tvcfdi generate output)")
    return main[0]


def load_firmware(directory, arith=None, config=None, model=None, spec=None, freqs=(0,), poles=None):
    """The :class:`LoadedFirmware` of a generated directory (module docstring, step 1)."""
    directory = Path(directory)
    description = directory / "design.json"
    if not description.is_file():
        raise ReplayError(f"--firmware {directory}: no design.json (give a generate-firmware or "
                          "tvcfdi generate output)")
    prefix = _prefix(directory)
    found = "q31" if prefix.endswith("_q31") else "float32"
    if arith is not None and arith != found:
        raise ReplayError(f"--arith {arith}: {directory} holds the {found} C ({prefix}.c)")
    arith = found
    if model is not None:
        prepared = prepare_model(model, spec, freqs=freqs, poles=poles, config_path=config, arith=arith)
        cfg = prepared.config
        design = prepared.design()
        source = f"--model {model} --spec {json.dumps(spec)}" + (f" --config {config}" if config else "")
    else:
        cfg = load_config(config)
        design = fly_safe_design(cfg)
        source = f"--config {cfg.path}"
    digest = hashlib.sha256(description.read_bytes()).hexdigest()
    if digest != design.digest:
        raise ReplayError(f"{description}: digest {digest[:16]}... is not that of the design of {source} "
                          f"({design.digest[:16]}...): give the configuration (and for a model, --model and "
                          "--spec) the firmware was generated from")
    realisation = backend(arith).realise(design, cfg)
    library = directory / "build" / f"lib{prefix}.so"
    build = None
    try:
        if not library.is_file():
            build = tempfile.TemporaryDirectory(prefix="tvcfdi-replay-")
            library = build_host(directory, prefix, build_dir=build.name)
        loaded = LoadedFirmware(Firmware(str(library), prefix, arith, design, realisation), directory, build)
        evaluator(loaded.firmware)          # loads the library: its digest is checked against the design
    except (FirmwareError, DeviceError, RuntimeError, OSError) as exc:
        raise ReplayError(f"--firmware {directory}: {exc}") from None
    return loaded


def fdi_inputs(design, log, source="log"):
    """``(inputs (n, n_raw) SI, time (n,) s)``: the rows the FDI steps on (module docstring, step 2)."""
    if "time" not in log:
        raise LogError(source, "column time", "missing: a log's rows need their time (s)")
    if "tick" in log:
        rows = np.flatnonzero(np.asarray(log["tick"], bool))
    else:
        t = np.asarray(log.time, float)
        if t.size < 2:
            raise LogError(source, "time", "fewer than two rows")
        dt = np.diff(t)
        if not (dt > 0).all():
            k = int(np.argmax(dt <= 0)) + 1
            raise LogError(source, f"time, row {k}", f"{t[k]!r} s does not follow {t[k - 1]!r} s")
        period = float(np.median(dt))
        step = design.sample_time / period
        k = round(step)
        if k < 1 or abs(step - k) > PERIOD_TOLERANCE * step:
            raise LogError(source, "time", f"rows every {period:.6g} s; the FDI steps every "
                                           f"{design.sample_time:.6g} s: the log must be sampled at the FDI rate "
                                           "or a whole multiple of it")
        gaps = dt > 2 * period
        if gaps.any():
            warnings.warn(f"{source}: {int(gaps.sum())} gaps between rows longer than twice the row period "
                          f"(the largest {dt.max():.4g} s at {t[int(np.argmax(dt))]:.4g} s): the FDI sees them "
                          "as consecutive samples")
        rows = np.arange(0, t.size, k)
    if rows.size == 0:
        raise LogError(source, "tick", "no row the firmware stepped on")
    cols = []
    for axis, name in design.raw_inputs:
        names = [f"{axis}.{LOG_COLUMNS[name]}"] if name in LOG_COLUMNS else []
        names.append(f"{axis}.{name}")
        col = next((n for n in names if n in log), None)
        if col is None:
            raise LogError(source, f"column {names[0]}", f"missing: the FDI reads {axis}.{name} "
                                                         f"(columns tried: {', '.join(names)})")
        cols.append(np.asarray(log[col], float)[rows])
    return np.column_stack(cols), np.asarray(log.time, float)[rows]


def run_firmware(loaded, inputs, time):
    """The C's outputs on ``inputs`` as an :class:`~tvcfdi.fdi_run.FdiRun`."""
    fw = loaded.firmware
    residuals, status, thresholds = evaluator(fw)(inputs)
    if thresholds is None:
        thresholds = [lim.threshold for ax in fw.design.axes for b in ax.banks for lim in b.limits]
    return FdiRun(fw.design, np.asarray(time, float), residuals, np.asarray(status, np.uint32), list(thresholds))


#: the text fields of an annotated fault (the others are numbers, SI)
TEXT_FIELDS = ("axis", "signal", "type", "label", "unit")


def annotated_faults(log, source="log"):
    """The injected faults a log's ``meta["faults"]`` annotates, as
    :class:`~sim_harness.sim.faults.Fault` (SI), or None without annotations."""
    items = log.meta.get("faults")
    if not items:
        return None
    if not isinstance(items, list):
        raise LogError(source, "meta.faults", "not a list of faults")
    fields = set(Fault.__dataclass_fields__)
    out = []
    for i, item in enumerate(items):
        where = f"meta.faults[{i}]"
        if not isinstance(item, dict):
            raise LogError(source, where, "not an object")
        unknown = sorted(set(item) - fields)
        if unknown:
            raise LogError(source, f"{where}.{unknown[0]}", "unknown field of a fault")
        for key in ("axis", "signal", "type", "start_s"):
            if key not in item:
                raise LogError(source, f"{where}.{key}", "missing")
        for key in TEXT_FIELDS:
            if key in item and not isinstance(item[key], str):
                raise LogError(source, f"{where}.{key}", f"{item[key]!r} is not a string")
        values = dict(item)
        for key, v in item.items():
            if key in TEXT_FIELDS or (key in ("value", "stop_s") and v is None):
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise LogError(source, f"{where}.{key}", f"{v!r} is not a finite number")
        if values.get("stop_s") is None:
            values["stop_s"] = math.inf
        out.append(Fault(**values))
    return out


def run_metrics(fdi, faults, settings, detect_window_s=1.0, recovery_s=1.0):
    """The campaign metrics of the replayed run (:func:`~tvcfdi.campaign.metrics.evaluate_run`),
    the FDI's samples counted from the first replayed row."""
    adaptive = any(fdi.adaptive(c) for c in range(len(fdi.thresholds)))
    return evaluate_run(bank_views(fdi.design), fdi.residuals, fdi.status, faults, fdi.design.sample_time,
                        settings.settle_samples, detect_window_s, recovery_s, None,
                        fdi.thresholds if adaptive else None)


def _table(columns, units, descriptions, meta):
    import pyarrow as pa

    fields, arrays = [], []
    for name, values in columns.items():
        arr = pa.array(np.asarray(values))
        fields.append(pa.field(name, arr.type, nullable=False,
                               metadata={"unit": units.get(name, ""), "description": descriptions.get(name, "")}))
        arrays.append(arr)
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata={b"tvcfdi.replay": json.dumps(meta)}))


def output_tables(fdi, meta):
    """``{file name: pyarrow Table}`` of the replay (module docstring, step 4)."""
    d = fdi.design
    units, desc = {"time": "s"}, {"time": "time of the log row the FDI stepped on"}
    res, thr, status = {"time": fdi.time}, {"time": fdi.time}, {"time": fdi.time}
    verdicts = {"axis": [], "bank": [], "start_s": [], "stop_s": [], "verdict": []}
    dt = d.sample_time
    for axis, b, cols, scol in fdi.banks():
        for c, sec, unit in zip(cols, b.sections, b.units or ("",) * len(cols)):
            key = f"{axis}.{sec.name}"
            res[key] = fdi.residuals[:, c]
            thr[key] = fdi.threshold_matrix()[:, c].astype(np.asarray(fdi.residuals).dtype)
            units[key] = unit
            desc[key] = f"residual {sec.name} of bank {b.name}, as the C computed it"
        key = f"{axis}.{b.name}"
        status[key] = np.asarray(fdi.status[:, scol], np.uint32)
        units[key], desc[key] = "", f"status word of bank {b.name} (docs/c-api.md)"
        v = fdi.verdicts(scol, b)
        change = np.flatnonzero(v[1:] != v[:-1]) + 1
        starts = np.concatenate([[0], change])
        stops = np.concatenate([change, [v.size]])
        for k0, k1 in zip(starts, stops):
            verdicts["axis"].append(axis)
            verdicts["bank"].append(b.name)
            verdicts["start_s"].append(float(fdi.time[k0]))
            verdicts["stop_s"].append(float(fdi.time[k1 - 1] + dt))
            verdicts["verdict"].append(str(v[k0]))
    thr_desc = {k: ("adaptive threshold (trace the C compared with)" if fdi.adaptive(i) else "fixed threshold")
                for i, k in enumerate(list(thr)[1:])}
    res_desc = {k: v for k, v in desc.items() if k in res}
    vunits = {"start_s": "s", "stop_s": "s"}
    vdesc = {"axis": "axis", "bank": "bank", "start_s": "first sample of the verdict",
             "stop_s": "end of its last sample", "verdict": "the bank's state (isolated: the fault it names)"}
    return {"residuals.parquet": _table(res, units, res_desc, meta),
            "thresholds.parquet": _table(thr, units, dict(thr_desc, time=desc["time"]), meta),
            "status.parquet": _table(status, units, desc, meta),
            "verdicts.parquet": _table(verdicts, vunits, vdesc, meta)}


def recorded_outputs(fdi, log, rows_time):
    """Compare the device's outputs a log carries (``<axis>.<residual>``,
    ``<axis>.status_<bank>``) with the replay: ``None`` without them, else
    ``(equal, first mismatch time or None)``."""
    names = [(f"{a}.{s.name}", c, "r") for a, b, cols, _ in fdi.banks() for c, s in zip(cols, b.sections)]
    names += [(f"{a}.status_{b.name}", scol, "s") for a, b, _, scol in fdi.banks()]
    if not all(n in log for n, _, _ in names):
        return None
    index = np.searchsorted(np.asarray(log.time, float), rows_time)
    bad = np.zeros(len(fdi), bool)
    for n, c, kind in names:
        rec = np.asarray(log[n])[index]
        if kind == "r":
            bad |= np.asarray(rec, np.float32).view(np.uint32) != np.asarray(fdi.residuals[:, c], np.float32).view(np.uint32)
        else:
            bad |= np.asarray(rec, np.uint32) != fdi.status[:, c]
    return (not bad.any(), float(rows_time[int(np.argmax(bad))]) if bad.any() else None)


def add_arguments(p):
    p.add_argument("log", metavar="LOG", help="recorded log (docs/log-format.md)")
    p.add_argument("--firmware", required=True, metavar="DIR",
                   help="a generate-firmware or tvcfdi generate output (its design.json and C)")
    p.add_argument("--arith", choices=("float32", "q31"), help="arithmetic of DIR's C (default: DIR's own)")
    p.add_argument("--out", required=True, help="output directory (new, empty or written by this command)")
    p.add_argument("--config", help="the configuration DIR was generated from (default configs/fly_safe.toml; "
                                    "with --model its FDI configuration)")
    p.add_argument("--model", help="for a tvcfdi generate output: the model file it was generated from")
    p.add_argument("--spec", help="with --model: the spec rows it was generated with, e.g. '[[1,0],[0,1]]'")
    p.add_argument("--weak", action="store_true", help="with --model: generated with --weak")
    p.add_argument("--freqs", help="with --model: generated with --freqs")
    p.add_argument("--poles", help="with --model: generated with --poles")
    add_log_arguments(p)
    p.add_argument("--no-plots", action="store_true", help="no figures")
    p.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")


def replay_command(args, model=None):
    """The command (module docstring); ``model``: for a ``tvcfdi generate``
    output, ``{"model", "spec", "freqs", "poles"}`` it was generated with."""
    import pyarrow.parquet as pq

    from tvcfdi import plots  # lazy: matplotlib

    def progress(message):
        if not args.no_progress:
            print(f"{TOOL}: {message}", file=sys.stderr, flush=True)

    check_writable(args.out)
    options = model or {}
    progress(f"reading {args.log}")
    log = read_log(args.log, args.format, args.mapping, None if options else args.config, args.dbc)
    progress(f"deriving the design of {args.firmware} and loading its library")
    loaded = load_firmware(args.firmware, args.arith, args.config, **options)
    design = loaded.firmware.design
    inputs, time = fdi_inputs(design, log, args.log)
    faults = annotated_faults(log, args.log)
    progress(f"replaying {inputs.shape[0]} samples through {loaded.firmware.prefix} ({loaded.firmware.arith})")
    fdi = run_firmware(loaded, inputs, time)
    recorded = recorded_outputs(fdi, log, time)
    metrics = run_metrics(fdi, faults, design.settings) if faults is not None else None
    meta = {"log": str(args.log), "firmware": str(args.firmware), "digest": design.digest,
            "arith": loaded.firmware.arith, "samples": int(len(fdi))}
    windows = plots.fault_windows(log.meta, float(time[-1] + design.sample_time)) if faults else []
    with staged_output(args.out, TOOL) as stage:
        for name, table in output_tables(fdi, meta).items():
            pq.write_table(table, stage / name)
        if metrics is not None:
            (stage / "metrics.json").write_text(json.dumps(metrics, indent=1) + "\n")
        if not args.no_plots:
            progress("drawing the figures")
            plots.write_fdi_figures(fdi, stage / "figures", windows, Path(args.log).name)
            if "tick" in log and all(f"{a}.beta_ref" in log for a in log.axes):
                plots.write_run_figures(log, stage / "figures", fdi)
    print(f"{TOOL}: {len(fdi)} samples of {args.log} through {loaded.firmware.prefix} "
          f"({loaded.firmware.arith}, digest {design.digest[:16]})")
    for axis, b, _, scol in fdi.banks():
        v = fdi.verdicts(scol, b)
        change = np.flatnonzero(v[1:] != v[:-1]) + 1
        events = ", ".join(f"{v[k]} @{fdi.time[k]:.3f} s" for k in np.concatenate([[0], change])[:6])
        print(f"  {axis}.{b.name}: {events}")
    if recorded is not None:
        equal, first = recorded
        print("  the device's recorded outputs: " + ("bit-identical to the replay" if equal
                                                     else f"DIFFER from the replay (first at {first:.4f} s)"))
    if metrics is not None:
        for f in metrics["faults"]:
            print(f"  fault {f['axis']} {f['label']}: {f['first_verdict']}"
                  + (f", detected after {f['detect_ms']:.0f} ms" if f["detect_ms"] is not None else "")
                  + (f", isolated after {f['isolate_ms']:.0f} ms" if f["isolate_ms"] is not None else ""))
        print(f"  false alarms: {len(metrics['false_alarms'])} episodes in {metrics['fault_free_s']:.1f} s "
              "of fault-free time")
    print(f"  wrote {args.out}")
    return 0 if recorded is None or recorded[0] else 1
