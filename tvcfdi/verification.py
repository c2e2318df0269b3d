"""Verify the generated FDI through its framed interfaces: simulate an
experiment, send the sensor samples to the FDI over the chosen transport
(direct ctypes call, CAN, or serial to a host program or to the emulated
Cortex-M7), and check that the residuals and status words that come back
are bit-identical to the direct host call and the float32 reference.
Prints the result and the frame statistics; exit 0 only if equivalent.
With --plot DIR, draws what came back over the link: each residual in its
unit over its threshold (fixed or adaptive), and each bank's verdict."""
from __future__ import annotations

import sys
import time

import numpy as np

from codegen.apps.fly_safe import fly_safe_design
from codegen.c.output import check_writable, staged_output
from codegen.config import load_config
from sim_harness.sim.simulator import simulate
from sim_harness.verify.device import DeviceError
from sim_harness.verify.reference import firmware_inputs, run_float32, threshold_traces
from sim_harness.verify.transports.auth import COUNTER_MAX, check_freshness
from sim_harness.verify.transports.node_build import BuildError
from sim_harness.verify.transports.links import TransportError, run_secured_frames
from sim_harness.verify.transports.verify import check_route, verify_inputs
from tvcfdi.fdi_run import FdiRun
from tvcfdi.simulate import seed_type

TOOL = "tvcfdi verify"


def add_arguments(parser):

    parser.add_argument("--target", choices=("host", "m7"), default="host",
                        help="host build, or the Cortex-M7 ELF under qemu-system-arm -M mps2-an500")
    parser.add_argument("--transport", choices=("direct", "can", "serial"), default="direct")
    parser.add_argument("--experiment", choices=("step", "sine", "mission"), default="sine")
    parser.add_argument("--scenario", help="fault scenario TOML (scenarios/)")
    parser.add_argument("--duration", type=float, help="seconds (default: the experiment's)")
    parser.add_argument("--seed", type=seed_type, default=0, help="seed of the simulated run (default 0)")
    parser.add_argument("--config", help="bench configuration TOML (default: configs/fly_safe.toml)")
    parser.add_argument("--can-interface", default="virtual", help="python-can interface (default virtual)")
    parser.add_argument("--can-channel", help="python-can channel, e.g. can0")
    parser.add_argument("--classic", action="store_true", help="classic CAN frames instead of CAN FD")
    parser.add_argument("--port", action="append",
                        help="serial port or pyserial URL of a running device, e.g. /dev/ttyACM0 "
                             "(repeat it for several lanes, in lane order)")
    parser.add_argument("--lanes", type=int,
                        help="serial lanes (1, 2, 4): default 1, the emulated M7 4 (docs/frames.md)")
    parser.add_argument("--key-file",
                        help="key of the authenticated frames (default $TVCFDI_KEY_FILE; docs/frames.md, "
                             "Authentication); never a file in the repository")
    parser.add_argument("--freshness", type=int, default=1,
                        help=f"first message counter to send, 1..{COUNTER_MAX}: the run begins by resynchronising "
                             "the device to it in a new epoch (docs/frames.md, Resynchronisation); refused when it "
                             "leaves no room for the run")
    parser.add_argument("--plot", metavar="DIR",
                        help="write figures of the outputs that came back (new, empty or written by this "
                             "command)")
    parser.add_argument("--no-progress", action="store_true", help="no progress on stderr")


def received_run(design, run, inputs, log):
    """What came back over the link as an :class:`~tvcfdi.fdi_run.FdiRun` at
    the log's tick times; thresholds from the float32 reference's chain signals
    (the C's own, bit for bit, when the run is equivalent)."""
    ticks = log.time[log["tick"].astype(bool)]
    ref = run_float32(design, inputs)
    return FdiRun(design, ticks, np.asarray(run.residuals, np.float32), np.asarray(run.status, np.uint32),
                  threshold_traces(design, ref.signals))


def cmd_verify(args):
    """Exit 0 if equivalent, 1 if not or if the link/device fails (bad options: ValueError, exit 2)."""
    from tvcfdi import plots  # lazy: matplotlib, only with --plot

    started = time.monotonic()

    def progress(message):
        if not args.no_progress:
            print(f"{TOOL}: [{time.monotonic() - started:5.1f} s] {message}", file=sys.stderr, flush=True)

    options = {}
    if args.transport != "direct":      # before anything is simulated or sent; the transport checks its lanes again
        check_freshness(args.freshness, run_secured_frames(args.lanes or len(args.port or ()) or 1))
    secured = dict(key_file=args.key_file, freshness=args.freshness)
    if args.transport == "can":
        options = dict(interface=args.can_interface, channel=args.can_channel, fd=not args.classic, **secured)
    elif args.transport == "serial":
        options = dict({k: v for k, v in (("port", args.port), ("lanes", args.lanes)) if v}, **secured)
    check_route(args.transport, args.target)
    if args.plot:
        check_writable(args.plot)
    design = fly_safe_design(load_config(args.config))
    progress(f"simulating {args.experiment}" + (f" with {args.scenario}" if args.scenario else ""))
    log = simulate(args.config, experiment=args.experiment, scenario=args.scenario, seed=args.seed,
                   duration=args.duration, progress=False if args.no_progress else None)
    inputs = firmware_inputs(design, log)
    progress(f"sending {inputs.shape[0]} samples to the {args.target} target over {args.transport}")
    try:
        result = verify_inputs(inputs, args.transport, args.target, args.config, **options)
    except (TransportError, BuildError, DeviceError) as exc:
        print(f"{TOOL}: error: {exc}", file=sys.stderr)
        return 1
    progress("compared with the float32 reference and the direct host call")
    print(result.report())
    if args.plot:
        fdi = received_run(design, result.run, inputs, log)
        with staged_output(args.plot, TOOL, keep_others=True) as tmp:
            plots.write_run_figures(log, tmp, fdi)
        print(f"  wrote figures to {args.plot}")
    return 0 if result.bit_exact else 1
