"""``tvcfdi``: the command line, a thin layer over the Python API.

    tvcfdi analyze MODEL [--json]      structure, achievable specs, reports (--performance: gaps)
    tvcfdi synthesize [MODEL] [--json] residual filters (default: the Fly Safe bank)
    tvcfdi generate --model M --spec ROWS --out DIR   verified C for any model (tvcfdi.model_firmware)
    tvcfdi simulate ...                the bench simulator (sim_harness)
    tvcfdi verify ...                  the generated FDI over CAN, serial, the emulated M7
    tvcfdi identify LOG... --out F     parameters from bench logs

MODEL is ``power-stage``, ``mechanical`` (Eq. 4 augmented with Eq. 12),
``mechanical-eq15`` or a TOML model file (docs/model-format.md).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import sympy as sp

from tvcfdi.identification import command as identify_cli
from codegen.c.build import FirmwareError
from codegen.c.output import OutputError
from tvcfdi.model_firmware import generate_model
from tvcfdi.campaign import commands as campaign_cli
from codegen.apps.fly_safe import (BUILTIN_MODELS, FLY_SAFE_NAMES, FLY_SAFE_SPECS, builtin_model,
                                   fly_safe_banks)
from codegen.config import ConfigError, load_config
from tvcfdi.console import entry_point
from codegen.fdi.approximate import afd_synthesize
from codegen.fdi.analysis import (achievable_specs, decision_table, detectability_report, fault_signature,
                                  performance)
from codegen.fdi.expressions import parse_expression
from codegen.fdi.model import ModelError, exact
from codegen.fdi.model_file import load_model_file
from codegen.fdi.model_matching import emm_synthesize, matching_distance
from codegen.fdi.synthesis import synthesize
from tvcfdi import simulate as sim_cli
from tvcfdi import verification as verify_cli


#: exit status after Ctrl-C: 128 + SIGINT, as a shell reports it
def _load_model(name, config_path, axis):
    if name in BUILTIN_MODELS:
        config = load_config(config_path)
        if axis not in config.axes:
            raise ConfigError(f"{config.path}: no axis {axis!r}; axes: {sorted(config.axes)}")
        return builtin_model(name, config, axis)
    path = Path(name)
    if path.suffix == ".toml" or path.exists():
        return load_model_file(path)
    raise ModelError(f"unknown model {name!r}: give power-stage, mechanical, mechanical-eq15 "
                     "or a TOML model file")


def _json_rows(flag, text, what, example):
    """A non-empty JSON list of lists, else ValueError naming the flag."""
    try:
        rows = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{flag} {text!r}: not a JSON list of {what} ({exc.msg})") from None
    if not (isinstance(rows, list) and rows and all(isinstance(r, list) for r in rows)):
        raise ValueError(f"{flag} {text!r}: expected a list of rows such as {example}")
    return rows


def _spec_rows(text, mf):
    rows = _json_rows("--spec", text, "0/1 rows", "[[1,0],[0,1]]")
    for i, row in enumerate(rows):
        bad = [x for x in row if type(x) is not int or x not in (0, 1)]
        if bad:
            raise ValueError(f"--spec {text!r}: row {i} entry {bad[0]!r} is not 0 or 1")
    return rows


def _poles_arg(text):
    """--poles: a JSON list of poles (numbers, a complex one as a string "-1+2j"),
    or one such list per spec row."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"--poles {text!r}: not JSON ({exc.msg}); e.g. '[-5, -6]', "
                         "'[\"-1+2j\", \"-1-2j\"]' or one list per row") from None

    def pole(x):
        if isinstance(x, (int, float)) and not isinstance(x, bool):
            return x
        if isinstance(x, str):
            try:
                return complex(x.replace(" ", "").replace("i", "j"))
            except ValueError:
                pass
        raise ValueError(f"--poles {text!r}: {x!r} is not a pole (a number, or a string such as "
                         "\"-1+2j\")")

    if isinstance(data, list) and data and all(isinstance(r, list) for r in data):
        return [[pole(x) for x in r] for r in data]
    if isinstance(data, list):
        return [pole(x) for x in data]
    raise ValueError(f"--poles {text!r}: expected a list such as '[-5, -6]' or one list per spec row")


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
        "method": f.method,
        "closed_form": f.closed_form,
        "Rf": [str(sp.cancel(e)) for e in f.Rf],
        **({"Rw": [str(e) for e in f.Rw]} if f.model.mw else {}),
    }


def cmd_analyze(args):
    model = _load_model(args.model, args.config, args.axis)
    freqs = _design_freqs(args)
    if args.spec and not args.performance:
        raise ValueError("--spec with analyze needs --performance (the rows to measure)")
    if (args.approximate or args.gap_target is not None) and not args.performance:
        raise ValueError("--approximate/--gap-target with analyze need --performance")
    specs = achievable_specs(model, freqs)
    perf = _performance(model, args, specs, freqs) if args.performance else None
    if args.json:
        data = {
            "model": model.name,
            "outputs": [s.name for s in model.outputs],
            "controls": [s.name for s in model.controls],
            "disturbances": [s.name for s in model.disturbances],
            "faults": model.fault_names,
            "noise": model.noise_names,
            "strong": not args.weak,
            "achievable_specs": specs.tolist(),
        }
        if perf is not None:
            data["performance"] = [{"name": p.name, "spec": list(f.spec), "order": f.order,
                                    "method": f.method, "closed_form": f.closed_form,
                                    "beta": p.beta, "gamma": p.gamma,
                                    "gap": None if p.gap == float("inf") else p.gap,
                                    "scond": p.scond, "fault_gains": p.fault_gains,
                                    "noise_gains": p.noise_gains} for f, p in perf]
        print(json.dumps(data, indent=2))
        return 0
    print(repr(model))
    print(f"Gf(s) (fault to output):\n{sp.pretty(model.Gf.applyfunc(sp.factor))}")
    print(f"\nachievable {'weak' if args.weak else 'strong (DC)'} fault signatures:")
    print(_matrix_text(specs, model.fault_names))
    print()
    print(detectability_report(model, freqs))
    if perf is not None:
        print("\nperformance (numeric at the parameter values; beta: H- index of the detected "
              "faults, gamma: H-inf of [decoupled faults, noise], gap = beta/gamma):")
        print(f"  {'residual':<24} {'order':>5} {'beta':>10} {'gamma':>10} {'gap':>10} {'scond':>7}"
              "  design")
        for f, p in perf:
            print(f"  {p.name:<24} {f.order:>5} {p.beta:10.4g} {p.gamma:10.4g} {p.gap:10.4g} "
                  f"{p.scond:7.3f}  {_design_text(f)}")
    return 0


def _rows_and_names(args, model, default):
    """Spec rows and residual names: --spec, else the paper's for a built-in
    model, else ``default``."""
    if args.spec:
        return _spec_rows(args.spec, model.mf), None
    if args.model in FLY_SAFE_SPECS:
        return FLY_SAFE_SPECS[args.model], FLY_SAFE_NAMES[args.model]
    return default, None


def _performance(model, args, specs, freqs):
    """(filter, Performance) for the --spec rows, else the paper's rows of a
    built-in model, else every achievable row."""
    rows, names = _rows_and_names(args, model, specs.tolist())
    if not rows:
        raise ValueError(f"{model.name}: no achievable spec row to measure the performance of")
    bank = _bank(model, rows, args, None, freqs, names)
    return list(zip(bank, performance(bank, freqs)))


def _reference_arg(text, model):
    """--reference: a JSON list of rows (one entry per fault) of numbers or
    expressions in s and the model's parameters, e.g. '[["s/(s+1)", 0]]'."""
    rows = _json_rows("--reference", text, "rows", "'[[\"1/(s+1)\", 0]]'")
    names = {str(sym): sym for sym in model.parameters}
    names[str(model.s)] = model.s
    out = []
    for i, row in enumerate(rows):
        entries = []
        for j, x in enumerate(row):
            if isinstance(x, bool) or not isinstance(x, (int, float, str)):
                raise ValueError(f"--reference row {i} entry {j}: {x!r} is not a number or expression")
            entries.append(sp.Integer(x) if isinstance(x, int) else exact(x) if isinstance(x, float)
                           else parse_expression(x, names, f"--reference row {i} entry {j}"))
        out.append(entries)
    if len({len(r) for r in out}) != 1:
        raise ValueError(f"--reference {text!r}: rows of different lengths")
    return sp.Matrix(out)


def _design_freqs(args):
    """Detection frequencies: --weak (None), --freqs, else DC."""
    if args.weak and args.freqs:
        raise ValueError("--weak and --freqs exclude each other")
    return None if args.weak else (_freqs_arg(args.freqs) if args.freqs else [0])


def _approximate_options(args, poles):
    """None (exact synthesis), or the afd_synthesize options of --approximate."""
    if not args.approximate:
        if args.gap_target is not None or args.max_order is not None or args.fastest_pole is not None:
            raise ValueError("--gap-target, --max-order and --fastest-pole need --approximate")
        return None
    if poles is not None:
        raise ValueError("--poles does not apply to --approximate (the noise whitening sets the "
                         "poles; --fastest-pole places any it does not supply)")
    return {"gap_target": args.gap_target, "max_order": args.max_order, "fastest_pole": args.fastest_pole}


def _bank(model, rows, args, poles, freqs, names):
    """Exact synthesis, or with --approximate the gap-maximising one."""
    options = _approximate_options(args, poles)
    if options is None:
        return synthesize(model, rows, poles, freqs=freqs, names=names)
    return afd_synthesize(model, rows, freqs=freqs, names=names, **options)


def _design_text(f):
    return f.method if f.closed_form else f"{f.method}, numeric at the parameter values"


def cmd_synthesize(args):
    poles = _poles_arg(args.poles) if args.poles else None
    freqs = _design_freqs(args)
    if args.model in (None, "fly-safe"):
        if poles is not None or args.weak or args.approximate or args.freqs:
            raise ValueError("--poles, --weak, --freqs and --approximate need a MODEL (the Fly Safe "
                             "bank has its own design)")
        config = load_config(args.config)
        banks = fly_safe_banks(config)
        groups = [(f"{axis}/{kind}", bank) for axis, kinds in banks.items()
                  for kind, bank in kinds.items()]
    elif args.reference:
        if args.spec or args.approximate or args.weak or args.freqs:
            raise ValueError("--reference sets the rows itself: no --spec, --approximate, --weak or --freqs")
        model = _load_model(args.model, args.config, args.axis)
        reference = _reference_arg(args.reference, model)
        bank = emm_synthesize(model, reference, poles=poles)
        groups = [(model.name, bank)]
        distance = dict(zip((f.name for f in bank), matching_distance(bank, reference)))
    else:
        model = _load_model(args.model, args.config, args.axis)
        rows, names = _rows_and_names(args, model, np.eye(model.mf, dtype=int).tolist())
        groups = [(model.name, _bank(model, rows, args, poles, freqs, names))]
    if args.json:
        print(json.dumps({name: {"filters": [_filter_json(f) | ({"distance": distance[f.name]}
                                                                if args.reference else {})
                                             for f in bank],
                                 "signature": fault_signature(bank).tolist(),
                                 "faults": _faults(bank)}
                          for name, bank in groups}, indent=2))
        return 0
    for name, bank in groups:
        print(f"== {name}: {len(bank)} residual filters, total order {bank.order}")
        for f in bank:
            print(f.describe())
        perf = performance(bank, freqs) if any(f.model.mw for f in bank) else []
        for f, p in zip(bank, perf):
            print(f"{f.name}: fault-to-noise gap {p.gap:.6g} (beta {p.beta:.6g}, gamma {p.gamma:.6g}; "
                  f"{_design_text(f)})")
        for f in bank if args.reference else ():
            print(f"{f.name}: model-matching distance ||[Rf - Mr, Rw]||_inf = {distance[f.name]:.6g}")
        print("fault signature (Eq. 8):")
        print(_matrix_text(fault_signature(bank), _faults(bank)))
        print("decision table:")
        print(decision_table(bank).format())
        print()
    return 0


def _freqs_arg(text):
    """--freqs: comma-separated frequencies (rad/s) of strong detection."""
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--freqs {text!r}: expected numbers separated by commas, e.g. 0,10") from None
    if not vals or any(not np.isfinite(v) or v < 0 for v in vals):
        raise ValueError(f"--freqs {text!r}: expected finite non-negative frequencies (rad/s)")
    return vals


def cmd_generate(args):
    model = load_model_file(args.model)
    rows = _spec_rows(args.spec, model.mf)
    if args.weak and args.freqs is not None:
        raise ValueError("--weak and --freqs exclude each other (weak: any nonzero response; --freqs: strong there)")
    freqs = None if args.weak else (_freqs_arg(args.freqs) if args.freqs is not None else (0,))
    poles = _poles_arg(args.poles) if args.poles else None
    approximate = _approximate_options(args, poles)
    log = (lambda m: None) if args.quiet else (lambda m: print(m, file=sys.stderr))
    try:
        summary = generate_model(args.model, rows, args.out, freqs=freqs, poles=poles, config_path=args.config,
                                 arith=args.arith, log=log, approximate=approximate)
    except OutputError as exc:
        print(f"tvcfdi generate: {exc}", file=sys.stderr)
        return 2
    except FirmwareError as exc:
        print(f"tvcfdi generate: error: {exc}\n(previous output left in place)", file=sys.stderr)
        return 1
    d = summary.design
    mc = summary.checked["model_check"]
    print(f"tvcfdi generate: {d.name}, {d.sample_rate_hz:g} Hz, digest {d.digest[:16]}, {args.arith}")
    print(f"  inputs: {', '.join(n for _, n in d.raw_inputs)}")
    for row in mc["rows"]:
        print(f"  {row['name']}: spec {row['spec']} observed {row['observed']}")
    print(f"  thresholds {mc['rule']}")
    print(f"  equivalence: {'PASS' if summary.bit_exact else 'FAIL'} on {len(summary.cases)} simulated runs "
          f"of {mc['samples']} samples")
    if summary.m7_size:
        print(f"  Cortex-M7 object: text {summary.m7_size['text']} B; state {summary.state_size_m7} B")
    print(f"  wrote {summary.out}")
    return 0


def _faults(bank):
    out = []
    for f in bank:
        out += [n for n in f.model.fault_names if n not in out]
    return out


def build_parser():
    parser = argparse.ArgumentParser(
        prog="tvcfdi",
        description="Nullspace FDI for EMA-driven TVC: analyse, synthesise, simulate, verify, identify, "
                    "measure detection performance (campaign, thresholds), and generate verified C for any "
                    "model (generate); the Fly Safe firmware is the companion command generate-firmware.")
    sub = parser.add_subparsers(dest="command", required=True)

    def approximate_args(p, freqs=True):
        if freqs:
            p.add_argument("--freqs", help="strong detection at these frequencies (rad/s, comma-separated; "
                                           "default 0); with --approximate also where the gap's fault "
                                           "side is measured (--weak: the whole axis)")
        p.add_argument("--approximate", action="store_true",
                       help="approximate FDI: decouple exactly, then maximise the fault-to-noise gap "
                            "(numeric at the parameter values; docs/synthesis.md)")
        p.add_argument("--gap-target", type=float, help="with --approximate: the least order whose gap "
                                                        "reaches this value (error if none does)")
        p.add_argument("--max-order", type=int, help="with --approximate: highest filter degree searched")
        p.add_argument("--fastest-pole", type=float,
                       help="with --approximate: rad/s of the poles the noise whitening does not supply "
                            "(default: ten times the fastest dynamics)")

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
    p.add_argument("--performance", action="store_true",
                   help="synthesise the rows (--spec, else the paper's or every achievable row) and "
                        "print each residual's fault sensitivity and fault-to-noise gap")
    p.add_argument("--spec", help="with --performance: spec rows as JSON, e.g. '[[1,0],[0,1]]'")
    approximate_args(p)
    p.set_defaults(func=cmd_analyze)

    p = sub.add_parser("synthesize", help="residual filters by the nullspace method",
                       description="Solve the exact FDI problem for each spec row and print the filters, "
                                   "their fault signature (Eq. 8) and the decision table (Table 2).")
    model_args(p, optional=True)
    p.add_argument("--spec", help="spec rows as JSON, e.g. '[[1,0],[0,1]]' (default: the paper's, "
                                  "or the identity for a model file)")
    p.add_argument("--poles", help="filter poles as JSON: one list for the bank, each row taking its "
                                   "first `order` (e.g. '[-5, -6]', complex ones as strings: "
                                   "'[\"-1+2j\", \"-1-2j\"]'), or one list per spec row")
    p.add_argument("--weak", action="store_true",
                   help="weak detection (nonzero transfer) instead of strong at DC")
    approximate_args(p)
    p.add_argument("--reference", help="exact model matching: the reference Mr as JSON rows, one entry "
                                       "per fault, numbers or expressions in s, e.g. "
                                       "'[[\"1/(s+1)\", 0], [0, \"2/(s+2)\"]]'")
    p.set_defaults(func=cmd_synthesize)

    p = sub.add_parser("generate", help="verified C for any model (synthesise, generate, prove bit-exact)",
                       description="Synthesise one residual per spec row for a TOML model, generate float32 "
                                   "or q31 C, build it and prove it bit-exact against the Python reference "
                                   "on a linear simulation of the model (docs/generate.md).")
    p.add_argument("--model", required=True, help="TOML model file (docs/model-format.md)")
    p.add_argument("--spec", required=True, help="spec rows as JSON, one column per fault, e.g. '[[1,0],[0,1]]'")
    p.add_argument("--weak", action="store_true", help="weak detection (nonzero transfer) instead of strong at DC")
    p.add_argument("--freqs", help="strong detection at these frequencies (rad/s, comma-separated; default 0)")
    p.add_argument("--poles", help="filter poles as JSON (as synthesize --poles)")
    approximate_args(p, freqs=False)
    p.add_argument("--config", help="FDI configuration TOML (docs/generate.md); default: every value derived")
    p.add_argument("--arith", choices=("float32", "q31"), default="float32", help="arithmetic of the C")
    p.add_argument("--out", required=True, help="output directory (new, empty or generated by tvc-fdi)")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=cmd_generate)

    p = sub.add_parser("simulate", help="run the Fly Safe bench simulator and plot",
                       description=(sim_cli.__doc__ or "Run the bench simulator.").strip())
    sim_cli.add_arguments(p)
    p.set_defaults(func=sim_cli.cmd_simulate)
    raw = argparse.RawDescriptionHelpFormatter
    for name, text, doc, add, run, formatter in (
            ("verify", "the FDI through CAN, serial or the emulated Cortex-M7", verify_cli.__doc__,
             verify_cli.add_arguments, verify_cli.cmd_verify, None),
            ("identify", "identify Eq. (2)/(4) parameters from bench logs", identify_cli.__doc__,
             identify_cli.add_arguments, identify_cli.cmd_identify, raw),
            ("campaign", "detection-performance campaign on Dask (FAR, delays, isolation)", campaign_cli.__doc__,
             campaign_cli.add_campaign_arguments, campaign_cli.cmd_campaign, raw),
            ("thresholds", "thresholds and persistence from a campaign's fault-free runs", campaign_cli.__doc__,
             campaign_cli.add_threshold_arguments, campaign_cli.run_thresholds, raw),
            ("compare", "two campaign summaries side by side (Markdown)", campaign_cli.COMPARE_DOC,
             campaign_cli.add_compare_arguments, campaign_cli.run_compare, None)):
        p = sub.add_parser(name, help=text, description=(doc or "").strip(),
                           **({"formatter_class": formatter} if formatter else {}))
        add(p)
        p.set_defaults(func=run)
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
