"""Verify the generated FDI through its framed interfaces: simulate an
experiment, send the sensor samples to the FDI over the chosen transport
(direct ctypes call, CAN, or serial to a host program or to the emulated
Cortex-M7), and check that the residuals and status words that come back
are bit-identical to the direct host call and the float32 reference.
Prints the result and the frame statistics; exit 0 only if equivalent."""
from __future__ import annotations

import sys

from tvcfdi.simulate import seed_type
from sim_harness.verify.device import DeviceError
from sim_harness.verify.transports.node_build import BuildError
from sim_harness.verify.transports.links import TransportError
from sim_harness.verify.transports.verify import verify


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
                        help="first freshness value to send: above the last a device that ran before took")


def cmd_verify(args):
    """Exit 0 if equivalent, 1 if not or if the link/device fails (bad options: ValueError, exit 2)."""
    options = {}
    secured = dict(key_file=args.key_file, freshness=args.freshness)
    if args.transport == "can":
        options = dict(interface=args.can_interface, channel=args.can_channel, fd=not args.classic, **secured)
    elif args.transport == "serial":
        options = dict({k: v for k, v in (("port", args.port), ("lanes", args.lanes)) if v}, **secured)
    try:
        result = verify(args.experiment, args.scenario, args.transport, args.target, args.duration, args.seed,
                        args.config, **options)
    except (TransportError, BuildError, DeviceError) as exc:
        print(f"tvcfdi verify: error: {exc}", file=sys.stderr)
        return 1
    print(result.report())
    return 0 if result.bit_exact else 1
