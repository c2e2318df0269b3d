"""``tvcfdi simulate``: run the bench twin, write the log and the figures.

Wired into the ``tvcfdi`` console script by the lead as::

    sub = subparsers.add_parser("simulate", help=...)
    tvcfdi.simulate.add_arguments(sub)
    sub.set_defaults(func=tvcfdi.simulate.cmd_simulate)

``cmd_simulate(args)`` returns the exit code: 0 on success, 2 for a bad input file
(the message names the file and the field), 1 for a simulation failure.
"""
from __future__ import annotations

import argparse
import sys
import tomllib
from pathlib import Path

from codegen.apps.fly_safe import fly_safe_design
from codegen.config import load_config
from sim_harness.sim.config import load_config as load_sim_config
from sim_harness.sim.errors import InputFileError
from sim_harness.sim.profiles import EXPERIMENTS
from sim_harness.sim.simulator import simulate
from sim_harness.verify.reference import residual_traces
from tvcfdi.console import entry_point

DESCRIPTION = "Simulate the Fly Safe TVC bench: writes <out>/<name>.npz (and .csv) and PNG figures."


def seed_type(text: str) -> int:
    """argparse type of ``--seed``: an integer >= 0 (numpy's seed sequences)."""
    try:
        seed = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if seed < 0:
        raise argparse.ArgumentTypeError(f"{seed} is negative; a seed is an integer >= 0")
    return seed


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    parser.description = DESCRIPTION
    parser.add_argument("--experiment", "-e", default=None,
                        help=f"one of {', '.join(EXPERIMENTS)}, or a CSV profile (time_s, <axis>_deg|_rad|_a); "
                             "default: the scenario's, else sine")
    parser.add_argument("--scenario", "-s", default=None, help="fault scenario TOML file (see scenarios/)")
    parser.add_argument("--config", "-c", default=None, help="bench configuration TOML (default: configs/fly_safe.toml)")
    parser.add_argument("--out", "-o", default="out/sim", help="output directory (default: out/sim)")
    parser.add_argument("--name", default=None, help="base name of the log files (default: experiment[-scenario])")
    parser.add_argument("--seed", type=seed_type, default=0, help="seed of all noise and disturbances (default 0)")
    parser.add_argument("--duration", type=float, default=None, help="seconds (default: the experiment's own)")
    parser.add_argument("--axes", default="pitch", help="axes the experiment moves, comma-separated (default pitch)")
    parser.add_argument("--format", default="npz,csv", help="log formats, comma-separated: npz, csv (default both)")
    parser.add_argument("--param", dest="profile_params", action="append", default=[], metavar="NAME=VALUE",
                        help="experiment generator parameter, e.g. amplitude_deg=3 or amplitudes_deg=[1,2,4]; repeatable")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a configuration value, e.g. simulator.disturbances.enabled=false "
                             "(VALUE is a TOML literal); repeatable")
    parser.add_argument("--no-plots", action="store_true", help="do not write figures")
    parser.add_argument("--no-residuals", action="store_true",
                        help="do not synthesise the configuration's FDI bank to plot its residuals")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def parse_assignments(items: list[str], option: str = "--set") -> dict:
    """``["a.b=1", "c=true"]`` -> ``{"a.b": 1, "c": True}`` (values are TOML literals, bare words are strings)."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise InputFileError(option, item, "expected KEY=VALUE")
        try:
            out[key.strip()] = tomllib.loads(f"v = {value.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            out[key.strip()] = value.strip()
    return out


def cmd_simulate(args: argparse.Namespace) -> int:
    from sim_harness.sim import plots  # lazy: matplotlib, only when a run is plotted

    try:
        overrides = parse_assignments(args.overrides, "--set")
        unknown = load_sim_config(args.config).unknown_keys(overrides)
        if unknown:
            raise InputFileError("--set", unknown[0], f"no such key in {args.config or 'configs/fly_safe.toml'}")
        profile_params = {k: (tuple(v) if isinstance(v, list) else v)
                          for k, v in parse_assignments(args.profile_params, "--param").items()}
        formats = [f.strip() for f in args.format.split(",") if f.strip()]
        for f in formats:
            if f not in ("npz", "csv"):
                raise InputFileError("--format", f, "must be npz or csv")
        log = simulate(args.config, experiment=args.experiment, scenario=args.scenario, seed=args.seed,
                       duration=args.duration, progress=False if args.no_progress else None, overrides=overrides,
                       profile_params=profile_params,
                       axes=tuple(a.strip() for a in args.axes.split(",") if a.strip()))
    except InputFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (FloatingPointError, RuntimeError) as exc:
        print(f"error: simulation failed: {exc}", file=sys.stderr)
        return 1
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    name = args.name or "-".join(x for x in (Path(str(log.meta["experiment"])).stem, log.meta["scenario"]) if x)
    written = [log.save(out / f"{name}.{f}") for f in formats]
    if not args.no_plots:
        written += plots.plot_run(log, out / f"{name}_figures",
                                  None if args.no_residuals else _residuals(args.config, log))
    print(f"simulated {log.meta['duration_s']:.3f} s of {log.meta['experiment']}"
          + (f" with scenario {log.meta['scenario']} ({log.meta['fault_mode']})" if log.meta["scenario"] else "")
          + f", seed {log.meta['seed']}")
    for p in written:
        print(f"  wrote {p}")
    return 0


def _residuals(config_path, log):
    """Residuals of the configuration's generated FDI design on the log (the
    synthesis and firmware design come from codegen; the plant stays ours)."""
    return residual_traces(fly_safe_design(load_config(config_path)), log)


@entry_point("tvcfdi simulate")
def main(argv=None) -> int:
    """Stand-alone entry point: ``python -m tvcfdi.simulate ...``."""
    parser = add_arguments(argparse.ArgumentParser(prog="tvcfdi simulate"))
    return cmd_simulate(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
