"""``tvcfdi``: the command line, a thin layer over the Python API.

    tvcfdi analyze MODEL [--json]      structure, achievable specs, reports
    tvcfdi synthesize [MODEL] [--json] residual filters (default: the Fly Safe bank)
    tvcfdi simulate ...                the bench simulator (sim_harness)
    tvcfdi verify ...                  the generated FDI over CAN, serial, the emulated M7
    tvcfdi identify LOG... --out F     parameters from bench logs

MODEL is ``power-stage``, ``mechanical`` (Eq. 4 augmented with Eq. 12),
``mechanical-eq15`` or a TOML model file (docs/model-format.md).
"""
from __future__ import annotations

import argparse
import functools
import json
import sys
import warnings
from pathlib import Path

import numpy as np
import sympy as sp

from .config import ConfigError, load_config
from .model import ModelError


#: exit status after Ctrl-C: 128 + SIGINT, as a shell reports it
EXIT_INTERRUPTED = 130


def entry_point(prog):
    """Decorate a console ``main(argv)``: a warning prints as one line
    ``<prog>: warning: ...`` and Ctrl-C as ``<prog>: interrupted`` with exit
    status :data:`EXIT_INTERRUPTED`, never as a traceback."""
    def decorate(main):
        @functools.wraps(main)
        def run(argv=None):
            with warnings.catch_warnings():
                warnings.showwarning = lambda message, *_a, **_k: print(f"{prog}: warning: {message}",
                                                                       file=sys.stderr)
                try:
                    return main(argv)
                except KeyboardInterrupt:
                    print(f"{prog}: interrupted", file=sys.stderr)
                    return EXIT_INTERRUPTED
        return run
    return decorate


def _load_model(name, config_path, axis):
    from .tvc_models import BUILTIN_MODELS, builtin_model

    if name in BUILTIN_MODELS:
        config = load_config(config_path)
        if axis not in config.axes:
            raise ConfigError(f"{config.path}: no axis {axis!r}; axes: {sorted(config.axes)}")
        return builtin_model(name, config, axis)
    path = Path(name)
    if path.suffix == ".toml" or path.exists():
        from .model_file import load_model_file

        return load_model_file(path)
    raise ModelError(f"unknown model {name!r}: give power-stage, mechanical, mechanical-eq15 "
                     "or a TOML model file")


def _spec_rows(text, mf):
    try:
        rows = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"--spec {text!r}: not a JSON list of 0/1 rows ({exc.msg})") from None
    if not (isinstance(rows, list) and rows and all(isinstance(r, list) for r in rows)):
        raise ValueError(f"--spec {text!r}: expected a list of rows such as [[1,0],[0,1]]")
    for i, row in enumerate(rows):
        bad = [x for x in row if type(x) is not int or x not in (0, 1)]
        if bad:
            raise ValueError(f"--spec {text!r}: row {i} entry {bad[0]!r} is not 0 or 1")
    return rows


def _matrix_text(rows, faults):
    head = "  ".join(f"{f:>6}" for f in faults)
    lines = ["  " + head]
    lines += ["  " + "  ".join(f"{int(x):>6}" for x in r) for r in rows]
    return "\n".join(lines)


def _filter_json(f):
    return {
        "name": f.name,
        "model": f.model.name,
        "spec": list(f.spec),
        "order": f.order,
        "inputs": list(f.inputs),
        "numerators": {n: [str(c) for c in num] for n, num in zip(f.inputs, f.numerators)},
        "denominator": [str(c) for c in f.denominator],
        "Rf": [str(sp.cancel(e)) for e in f.Rf],
    }


def cmd_analyze(args):
    from .analysis import achievable_specs, detectability_report

    model = _load_model(args.model, args.config, args.axis)
    freqs = None if args.weak else [0]
    specs = achievable_specs(model, freqs)
    if args.json:
        print(json.dumps({
            "model": model.name,
            "outputs": [s.name for s in model.outputs],
            "controls": [s.name for s in model.controls],
            "disturbances": [s.name for s in model.disturbances],
            "faults": model.fault_names,
            "strong": not args.weak,
            "achievable_specs": specs.tolist(),
        }, indent=2))
        return 0
    print(repr(model))
    print(f"Gf(s) (fault to output):\n{sp.pretty(model.Gf.applyfunc(sp.factor))}")
    print(f"\nachievable {'weak' if args.weak else 'strong (DC)'} fault signatures:")
    print(_matrix_text(specs, model.fault_names))
    print()
    print(detectability_report(model, freqs))
    return 0


def cmd_synthesize(args):
    from .analysis import decision_table, fault_signature
    from .synthesis import synthesize
    from .tvc_models import FLY_SAFE_NAMES, FLY_SAFE_SPECS, fly_safe_banks

    if args.model in (None, "fly-safe"):
        config = load_config(args.config)
        banks = fly_safe_banks(config)
        groups = [(f"{axis}/{kind}", bank) for axis, kinds in banks.items()
                  for kind, bank in kinds.items()]
    else:
        model = _load_model(args.model, args.config, args.axis)
        names = None
        if args.spec:
            rows = _spec_rows(args.spec, model.mf)
        elif args.model in FLY_SAFE_SPECS:
            rows, names = FLY_SAFE_SPECS[args.model], FLY_SAFE_NAMES[args.model]
        else:
            rows = np.eye(model.mf, dtype=int).tolist()
        groups = [(model.name, synthesize(model, rows, names=names))]
    if args.json:
        print(json.dumps({name: {"filters": [_filter_json(f) for f in bank],
                                 "signature": fault_signature(bank).tolist(),
                                 "faults": _faults(bank)}
                          for name, bank in groups}, indent=2))
        return 0
    for name, bank in groups:
        print(f"== {name}: {len(bank)} residual filters, total order {bank.order}")
        for f in bank:
            print(f.describe())
        print("fault signature (Eq. 8):")
        print(_matrix_text(fault_signature(bank), _faults(bank)))
        print("decision table:")
        print(decision_table(bank).format())
        print()
    return 0


def _faults(bank):
    out = []
    for f in bank:
        out += [n for n in f.model.fault_names if n not in out]
    return out


def build_parser():
    parser = argparse.ArgumentParser(
        prog="tvcfdi",
        description="Nullspace FDI for EMA-driven TVC: analyse, synthesise, simulate, verify, identify. "
                    "C generation is the companion command generate-firmware.")
    sub = parser.add_subparsers(dest="command", required=True)

    def model_args(p, optional=False):
        p.add_argument("model", nargs="?" if optional else None,
                       help="power-stage | mechanical | mechanical-eq15 | a TOML model file"
                            + (" (default: the whole Fly Safe bank, both axes)" if optional else ""))
        p.add_argument("--config", help="bench configuration TOML (default: configs/fly_safe.toml)")
        p.add_argument("--axis", default="pitch", help="TVC axis of a built-in model (default pitch)")
        p.add_argument("--json", action="store_true", help="machine-readable output")

    p = sub.add_parser("analyze", help="achievable fault signatures, detectability and isolability",
                       description="Print the model's structure, all achievable fault signature rows "
                                   "(strong at DC unless --weak) and a detectability/isolability report.")
    model_args(p)
    p.add_argument("--weak", action="store_true", help="weak specs (nonzero transfer) instead of strong at DC")
    p.set_defaults(func=cmd_analyze)

    p = sub.add_parser("synthesize", help="residual filters by the nullspace method",
                       description="Solve the exact FDI problem for each spec row and print the filters, "
                                   "their fault signature (Eq. 8) and the decision table (Table 2).")
    model_args(p, optional=True)
    p.add_argument("--spec", help="spec rows as JSON, e.g. '[[1,0],[0,1]]' (default: the paper's, "
                                  "or the identity for a model file)")
    p.set_defaults(func=cmd_synthesize)

    try:
        from sim_harness import cli as sim_cli
    except ImportError:
        sim_cli = None
    if sim_cli is not None:
        p = sub.add_parser("simulate", help="run the Fly Safe bench simulator and plot",
                           description=(sim_cli.__doc__ or "Run the bench simulator.").strip())
        sim_cli.add_arguments(p)
        p.set_defaults(func=sim_cli.run)
        from sim_harness import verify_cli
        p = sub.add_parser("verify", help="the FDI through CAN, serial or the emulated Cortex-M7",
                           description=(verify_cli.__doc__ or "").strip())
        verify_cli.add_arguments(p)
        p.set_defaults(func=verify_cli.run)
    from . import identify_cli
    p = sub.add_parser("identify", help="identify Eq. (2)/(4) parameters from bench logs",
                       description=(identify_cli.__doc__ or "").strip(),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    identify_cli.add_arguments(p)
    p.set_defaults(func=identify_cli.run)
    return parser


@entry_point("tvcfdi")
def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, OSError) as exc:  # ModelError, ConfigError, SynthesisError are ValueErrors
        print(f"tvcfdi {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
