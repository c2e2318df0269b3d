"""``tvcfdi simulate``: run the bench twin, write the log and the figures.

``cmd_simulate(args)`` returns the exit code: 0 on success, 2 for a bad input file
(the message names the file and the field) or an output directory the tool
did not create (:mod:`codegen.c.output`: files are added beside the earlier
runs of this command, a user's file is never replaced), 1 for a simulation failure.
"""
from __future__ import annotations

import argparse
import sys
import tomllib
from pathlib import Path

from codegen.apps.fly_safe import fly_safe_design
from codegen.c.output import OutputError, check_writable, staged_output
from codegen.config import load_config
from sim_harness.sim.config import load_config as load_sim_config
from sim_harness.sim.errors import InputFileError
from sim_harness.sim.profiles import EXPERIMENTS
from sim_harness.sim.simulator import simulate
from sim_harness.verify.reference import firmware_inputs
from tvcfdi.console import entry_point, input_error
from tvcfdi.fdi_run import reference_run
from tvcfdi.sd_log import write_twin_sd_log

DESCRIPTION = ("Simulate the Fly Safe TVC bench: writes <out>/<name>.parquet (docs/log-format.md; npz, csv "
               "or the Teensy SD log with --format) and PNG figures of the signals and of the FDI's residuals "
               "over their thresholds with each bank's verdict.")
TOOL = "tvcfdi simulate"
#: --format names and their file suffixes (teensy: the sketch's SD log, docs/sd-log.md)
LOG_FORMATS = {"parquet": "parquet", "npz": "npz", "csv": "csv", "teensy": "bin"}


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
    parser.add_argument("--out", "-o", default="out/sim",
                        help="output directory: new, empty, or written by this command (default: out/sim)")
    parser.add_argument("--name", default=None, help="base name of the log files (default: experiment[-scenario])")
    parser.add_argument("--seed", type=seed_type, default=0, help="seed of all noise and disturbances (default 0)")
    parser.add_argument("--duration", type=float, default=None, help="seconds (default: the experiment's own)")
    parser.add_argument("--axes", default="pitch", help="axes the experiment moves, comma-separated (default pitch)")
    parser.add_argument("--format", default="parquet",
                        help="log formats, comma-separated: parquet, npz, csv, teensy (the sketch's SD log, "
                             "docs/sd-log.md, with the generated FDI's outputs; <name>.bin) (default parquet)")
    parser.add_argument("--param", dest="profile_params", action="append", default=[], metavar="NAME=VALUE",
                        help="experiment generator parameter, e.g. amplitude_deg=3 or amplitudes_deg=[1,2,4]; repeatable")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a configuration value, e.g. simulator.disturbances.enabled=false "
                             "(VALUE is a TOML literal); repeatable")
    parser.add_argument("--no-plots", action="store_true", help="do not write figures")
    parser.add_argument("--no-residuals", action="store_true",
                        help="do not run the configuration's FDI to plot its residuals")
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
    from tvcfdi import plots  # lazy: matplotlib, only when a run is plotted

    try:
        overrides = parse_assignments(args.overrides, "--set")
        unknown = load_sim_config(args.config).unknown_keys(overrides)
        if unknown:
            raise InputFileError("--set", unknown[0], f"no such key in {args.config or 'configs/fly_safe.toml'}")
        profile_params = {k: (tuple(v) if isinstance(v, list) else v)
                          for k, v in parse_assignments(args.profile_params, "--param").items()}
        check_writable(args.out)          # before the simulation: a refused directory costs nothing
        formats = [f.strip() for f in args.format.split(",") if f.strip()]
        for f in formats:
            if f not in LOG_FORMATS:
                raise InputFileError("--format", f, f"must be one of {', '.join(LOG_FORMATS)}")
        log = simulate(args.config, experiment=args.experiment, scenario=args.scenario, seed=args.seed,
                       duration=args.duration, progress=False if args.no_progress else None, overrides=overrides,
                       profile_params=profile_params,
                       axes=tuple(a.strip() for a in args.axes.split(",") if a.strip()))
    except (InputFileError, OutputError) as exc:
        return input_error(TOOL, exc)
    except (FloatingPointError, RuntimeError) as exc:
        print(f"{TOOL}: error: simulation failed: {exc}", file=sys.stderr)
        return 1
    out = Path(args.out)
    name = args.name or "-".join(x for x in (Path(str(log.meta["experiment"])).stem, log.meta["scenario"]) if x)
    files = [out / f"{name}.{LOG_FORMATS[f]}" for f in formats]
    try:
        with staged_output(out, TOOL, keep_others=True) as tmp:
            for f, path in zip(formats, files):
                if f == "teensy":
                    write_twin_sd_log(tmp / path.name, log, load_config(args.config))
                else:
                    log.save(tmp / path.name)
            if not args.no_plots:
                plots.write_run_figures(log, tmp / f"{name}_figures",
                                        None if args.no_residuals else fdi_of_log(args.config, log))
    except OutputError as exc:
        return input_error(TOOL, exc)
    written = files + ([] if args.no_plots else [out / f"{name}_figures"])
    print(f"simulated {log.meta['duration_s']:.3f} s of {log.meta['experiment']}"
          + (f" with scenario {log.meta['scenario']} ({log.meta['fault_mode']})" if log.meta["scenario"] else "")
          + f", seed {log.meta['seed']}")
    for p in written:
        print(f"  wrote {p}")
    return 0


def fdi_of_log(config_path, log, design=None):
    """The configuration's FDI (its bit-exact float32 reference) on a twin's
    log, as a :class:`~tvcfdi.fdi_run.FdiRun` at the log's 1 kHz tick times:
    residuals, adaptive threshold traces and status words."""
    design = design or fly_safe_design(load_config(config_path))
    ticks = log.time[log["tick"].astype(bool)]
    return reference_run(design, firmware_inputs(design, log), ticks)


@entry_point("tvcfdi simulate")
def main(argv=None) -> int:
    """Stand-alone entry point: ``python -m tvcfdi.simulate ...``."""
    parser = add_arguments(argparse.ArgumentParser(prog="tvcfdi simulate"))
    return cmd_simulate(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
