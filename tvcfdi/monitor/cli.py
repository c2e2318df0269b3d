"""The ``tvcfdi monitor`` command line (tvcfdi.monitor, docs/monitor.md)."""
from __future__ import annotations

import argparse
import asyncio
import signal
import sys
import threading
import time
from pathlib import Path

from codegen.apps.fly_safe import fly_safe_banks, fly_safe_wiring
from codegen.c.frame_layer import check_against_design
from codegen.c.float32 import signal_units
from codegen.config import ConfigError, load_config
from codegen.discrete.design import design_firmware
from codegen.discrete.evaluation import STATE_NAMES
from sim_harness.sim.errors import InputFileError
from sim_harness.sim.simulator import simulate
from sim_harness.verify.reference import firmware_inputs
from sim_harness.verify.transports.links import CanTransport, SerialTransport
from tvcfdi.monitor.recording import Recorder, columns
from tvcfdi.monitor.server import Hub, serve
from tvcfdi.monitor.sources import CanTelemetry, Feed, SerialTelemetry


def add_arguments(p):
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--serial", metavar="PORT", help="serial port or pyserial URL of the target (a Teensy's USB)")
    src.add_argument("--can", metavar="CHANNEL", help="CAN channel (e.g. can0; with --can-interface virtual: a name)")
    src.add_argument("--target", choices=("host", "m7"),
                     help="with --feed: the host node on a pty, or the emulated Cortex-M7 (QEMU)")
    p.add_argument("--can-interface", default="socketcan", help="python-can interface (default socketcan)")
    p.add_argument("--classic", action="store_true", help="classic CAN frames instead of CAN FD")
    p.add_argument("--feed", metavar="EXPERIMENT",
                   help="be the harness: simulate this experiment (step, sine, mission) on the twin and send it")
    p.add_argument("--scenario", help="with --feed: fault scenario TOML (scenarios/)")
    p.add_argument("--duration", type=float, help="with --feed: seconds (default: the experiment's)")
    p.add_argument("--seed", type=int, default=0, help="with --feed: seed of the twin's noise (default 0)")
    p.add_argument("--speed", type=float, default=1.0,
                   help="with --feed: times real time (default 1; 0: as fast as the link goes)")
    p.add_argument("--key-file", help="authentication key of the secured frames (default $TVCFDI_KEY_FILE)")
    p.add_argument("--freshness", type=int, default=1, help="with --feed: first freshness value (docs/frames.md)")
    p.add_argument("--record", help="Parquet file to record to (must not exist; default "
                                    "out/monitor/<date>-<time>.parquet)")
    p.add_argument("--config", help="bench configuration TOML (default: configs/fly_safe.toml)")
    p.add_argument("--host", default="127.0.0.1", help="address the page is served on (default 127.0.0.1)")
    p.add_argument("--http-port", type=int, default=8050, help="port of the page (default 8050; 0: any free)")
    p.add_argument("--exit-when-done", action="store_true",
                   help="with --feed: stop serving once the run is sent and recorded")
    p.add_argument("--no-wait", action="store_true",
                   help="with --feed: start the run at once (default: when the first page opens)")
    return p


def _fail(msg):
    print(f"tvcfdi monitor: error: {msg}", file=sys.stderr)
    return 2


def page_meta(design, spec, source, recording):
    """What the page shows: names, units, thresholds, faults, state names."""
    banks, index, status_index = [], 0, 0
    for ax in design.axes:
        for b in ax.banks:
            res = []
            for sec, lim, unit in zip(b.sections, b.limits, b.units or ("",) * len(b.sections)):
                res.append({"name": sec.name, "unit": unit, "threshold": float(lim.threshold),
                            "adaptive": lim.adaptive is not None, "index": index})
                index += 1
            banks.append({"axis": ax.name, "name": b.name, "residuals": res, "faults": list(b.logic.faults),
                          "status_index": status_index})
            status_index += 1
    return {"name": design.name, "digest": design.digest, "axes": [a.name for a in design.axes],
            "inputs": list(spec.inputs), "banks": banks, "n_residuals": index, "states": list(STATE_NAMES),
            "source": source, "recording": str(recording)}


def _check(args):
    if args.target and not args.feed:
        raise InputFileError("--target", args.target, "needs --feed (the host node and the M7 only answer samples)")
    for opt in ("scenario", "duration"):
        if getattr(args, opt) is not None and not args.feed:
            raise InputFileError(f"--{opt}", getattr(args, opt), "only with --feed")
    if args.speed < 0:
        raise InputFileError("--speed", args.speed, "must be >= 0")
    if args.scenario and not Path(args.scenario).is_file():
        raise InputFileError("--scenario", args.scenario, "no such file")
    record = Path(args.record) if args.record else Path("out/monitor") / time.strftime("%Y%m%d-%H%M%S.parquet")
    if record.suffix != ".parquet":
        raise InputFileError("--record", record, "the recording is Parquet: give a .parquet file")
    if record.exists():
        raise InputFileError("--record", record, "exists; the monitor does not overwrite a file")
    return record


def _source(args, config, design, spec):
    if args.feed:
        log = simulate(args.config, experiment=args.feed, scenario=args.scenario, seed=args.seed,
                       duration=args.duration, progress=False)
        inputs = firmware_inputs(design, log)
        if args.can:
            transport = CanTransport(spec, interface=args.can_interface, channel=args.can, fd=not args.classic,
                                     key_file=args.key_file, freshness=args.freshness)
            where = f"CAN {args.can_interface}:{args.can}"
        else:
            transport = SerialTransport(spec, target=args.target or "host", port=args.serial,
                                        key_file=args.key_file, freshness=args.freshness)
            where = args.serial or f"the {args.target} target"
        label = f"feeding {args.feed}" + (f" + {Path(args.scenario).stem}" if args.scenario else "")
        return Feed(transport, inputs, design.sample_time, args.speed), f"{label} to {where}"
    if args.can:
        return CanTelemetry(spec, args.can, args.can_interface, fd=not args.classic), \
            f"listening on CAN {args.can_interface}:{args.can}"
    return SerialTelemetry(spec, args.serial), f"bench telemetry on {args.serial}"


def _pump(source, recorder, hub, done, wait):
    """The source thread: samples into the recording and the page (a feed
    starts when a page is open, unless not ``wait``)."""
    n_in = None
    try:
        while wait and not hub.connected.wait(0.1):
            if source.stop:
                raise RuntimeError("stopped before a page opened")
        for s in source:
            n_in = n_in or len(s.inputs)
            recorder.add([s.time, True, s.seq, *s.inputs.tolist(), *s.residuals.tolist(),
                          *[int(w) for w in s.status]])
            hub.add(s, source.stats)
        message = "run complete"
    except Exception as exc:        # a link that died: say so on the page, keep what was recorded
        message = f"source stopped: {exc}"
    finally:
        path = recorder.close()
    hub.finish(f"{message}; {recorder.count} samples recorded to {path}")
    print(f"tvcfdi monitor: {message}; {recorder.count} samples recorded to {path}", flush=True)
    done.set()


def cmd_monitor(args):
    try:
        record = _check(args)
        config = load_config(args.config)
        banks = fly_safe_banks(config)
        design = design_firmware(config, banks)
        spec = config.required("frames")
        check_against_design(spec, design)
        source, label = _source(args, config, design, spec)
    except (InputFileError, ConfigError, ValueError, OSError) as exc:
        return _fail(exc)
    wiring = fly_safe_wiring(config, len(design.axes))
    log_cols = {n: wiring.reading(n).log_column or n for n in spec.inputs}
    units = signal_units(banks)
    meta = {"config_name": design.name, "digest": design.digest, "axes": [a.name for a in design.axes],
            "sample_period_s": design.sample_time, "log_period_s": design.sample_time, "source": label,
            "format": "tvcfdi-monitor"}
    record.parent.mkdir(parents=True, exist_ok=True)
    recorder = Recorder(record, columns(design, log_cols, units), meta)
    hub = Hub(page_meta(design, spec, label, record), design.sample_time)
    done = threading.Event()
    pump = threading.Thread(target=_pump, args=(source, recorder, hub, done, bool(args.feed) and not args.no_wait),
                            daemon=True)

    async def main():
        loop = asyncio.get_running_loop()
        stop = asyncio.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        server = asyncio.create_task(serve(hub, args.host, args.http_port,
                                           lambda url: print(f"tvcfdi monitor: {label}; page {url}", flush=True)))
        pump.start()
        while not stop.is_set() and not server.done():
            if args.exit_when_done and done.is_set():
                await asyncio.sleep(1.0)        # the page's last batch
                break
            await asyncio.sleep(0.1)
        server.cancel()
        try:
            await server
        except asyncio.CancelledError:
            pass
        except OSError as exc:
            raise OSError(f"--http-port {args.http_port}: {exc.strerror or exc}") from None

    try:
        asyncio.run(main())
    except OSError as exc:
        source.close()
        pump.join(5.0) if pump.is_alive() else None
        recorder.close()
        return _fail(exc)
    source.close()
    pump.join(10.0)
    return 0


def main(argv=None):
    return cmd_monitor(add_arguments(argparse.ArgumentParser(prog="tvcfdi monitor")).parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
