"""Cortex-M7 figures of the q31 FDI against the float32 FDI, side by side:

* code size: ``arm-none-eabi-size`` of each object (``-O2``, the generator's
  M7 flags), and the state size;
* instructions per 1 ms step: each variant is linked bare-metal with a small
  driver (``bench_step`` = one ``<prefix>_step`` of both axes) and run in the
  ``unicorn`` emulator (Cortex-M7 model, Thumb-2); a code hook counts every
  executed instruction. Inputs are the simulated sine experiment (float32 SI
  for the float build, the integer codes for the q31 build), fed sample by
  sample; the count is averaged over steps after the warm-up inhibit window
  (``--skip``), so both builds run their full evaluation path;
* instructions per step by path, mean and max after the warm-up: fault-free
  sine, the Section 6.3 faults active (power-stage unit fault, Fig. 16;
  beta then y_a, Fig. 18: residuals firing, persistence counting, isolated),
  every bank of both axes faulty from the same sample (the onset: every
  residual counting up, every pattern changing, every hold running; the worst
  path, scenarios/every_bank_faulty.toml), the same with i_meas_1 of both
  axes invalid for one sample 5 ms after the onset (the worst path found:
  r2_PS returns while every other bank is faulty, the step its 300-sample
  inhibit ends), and every reading invalid (NaN: held, every residual
  inhibited).

    python3 benchmarks/bench_fixedpoint.py [--steps 1000] [--skip 400]
        [--config FILE --float32 DIR --q31 DIR]   # another configuration's generated outputs

Instruction counts are not cycles: the M7's dual issue, the FPU latency and
the memory wait states are not modelled (unicorn executes, it does not time).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from codegen.c.build_rules import FLAGS
from sim_harness.verify.m7_emulator import run_on_m7


def measure(src_dir, prefix, rows, skip, n_residuals, n_status):
    """Object sizes, mean/min/max instructions per step after ``skip``, last residuals."""
    res, _, counts, size = run_on_m7(src_dir, prefix, rows, n_residuals, n_status, count=True)
    steady = counts[skip:]
    return size, float(steady.mean()), int(steady.min()), int(steady.max()), res[-1]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--skip", type=int, default=400, help="warm-up steps not counted (inhibit: 300)")
    parser.add_argument("--config", default=None, help="configuration of --float32/--q31 (default: the built-in)")
    parser.add_argument("--float32", type=Path, default=ROOT / "generated" / "fly_safe",
                        help="generate-firmware output of --config")
    parser.add_argument("--q31", type=Path, default=ROOT / "generated" / "fly_safe_q31",
                        help="generate-firmware --arith q31 output of --config")
    args = parser.parse_args(argv)
    from codegen.config import load_config
    from codegen.apps.fly_safe import fly_safe_design
    from codegen.discrete.qformats import design_fixed
    from sim_harness.sim.simulator import simulate
    from sim_harness.verify.reference import firmware_inputs

    config = load_config(args.config)
    design = fly_safe_design(config)
    fixed = design_fixed(design, config)
    log = simulate(None, experiment="sine", duration=(args.steps + 10) / 1000.0, seed=0, progress=False)
    x = firmware_inputs(design, log)[:args.steps]
    variants = [("float32", args.float32, "fdi_fly_safe", x.astype(np.float32)),
                ("q31", args.q31, "fdi_fly_safe_q31", fixed.codes(x).astype(np.int32))]
    n_res = sum(len(b.sections) for a in design.axes for b in a.banks)
    n_status = sum(len(a.banks) for a in design.axes)
    results = {k: measure(d, p, rows, args.skip, n_res, n_status) for k, d, p, rows in variants}
    from sim_harness.verify.fixed_reference import run_fixed
    from sim_harness.verify.reference import run_float32
    expect = {"float32": run_float32(design, x).residuals[-1], "q31": run_fixed(fixed, fixed.codes(x)).residuals[-1]}
    for k in results:  # the emulated step computed what the references compute
        assert np.array_equal(results[k][4].view(np.uint32), np.asarray(expect[k], results[k][4].dtype).view(np.uint32)), k
    print(f"Cortex-M7, arm-none-eabi-gcc {' '.join(FLAGS['m7'])}; {args.steps - args.skip} steps of the sine "
          f"experiment after {args.skip} warm-up steps, both axes, unicorn instruction counts")
    print(f"{'':<28}{'float32':>12}{'q31':>12}")
    for key in ("text", "data", "bss"):
        print(f"{'object ' + key + ' (B)':<28}{results['float32'][0][key]:>12}{results['q31'][0][key]:>12}")
    print(f"{'instructions/step (mean)':<28}{results['float32'][1]:>12.1f}{results['q31'][1]:>12.1f}")
    print(f"{'instructions/step (min-max)':<28}{'%d-%d' % results['float32'][2:4]:>12}"
          f"{'%d-%d' % results['q31'][2:4]:>12}")
    print("last step's residuals bit-identical to the host references: yes")
    print_paths(design, fixed, variants, args.skip, n_res, n_status)
    return 0


def path_inputs(design, skip):
    """SI rows per path: ``{name: (n, n_inputs)}``, ``skip`` warm-up rows first."""
    from sim_harness.sim.simulator import simulate
    from sim_harness.verify.reference import firmware_inputs
    scenarios = ROOT / "scenarios"
    paths = {}
    for name, scenario, t0 in (("Fig. 16 faults active", "ps_unit_then_sensor1.toml", 10.5),
                               ("Fig. 18 faults active", "ma_beta_then_ya.toml", 20.5),
                               ("every bank faulty at once", "every_bank_faulty.toml", 10.0)):
        log = simulate(None, scenario=scenarios / scenario, duration=t0 + 1.0, seed=0, progress=False)
        x = firmware_inputs(design, log)
        paths[name] = np.concatenate([x[:skip], x[int(t0 * 1000) - 500:int(t0 * 1000) + 500]])
    x = paths["every bank faulty at once"].copy()     # i_meas_1 of both axes invalid 5 ms after the onset:
    n_raw = len(design.axes[0].chain.raw_inputs)     # r2_PS returns, counting up, as its inhibit ends
    x[skip + 505, [a * n_raw + design.axes[a].chain.raw_inputs.index("i_meas_1") for a in range(len(design.axes))]] = np.nan
    paths["every bank, i_meas_1 lost"] = x
    x = paths["Fig. 16 faults active"].copy()
    x[skip:] = np.nan
    paths["every reading invalid"] = x
    return paths


def print_paths(design, fixed, variants, skip, n_res, n_status):
    rows = {"fault-free sine": {k: r for k, _, _, r in variants}}
    for name, x in path_inputs(design, skip).items():
        rows[name] = {"float32": x.astype(np.float32), "q31": fixed.codes(x).astype(np.int32)}
    print(f"instructions/step by path, mean / max after {skip} warm-up steps:")
    worst = {}
    for name, by_variant in rows.items():
        cells = []
        for key, d, prefix, _ in variants:
            _, mean, _, top, _ = measure(d, prefix, by_variant[key], skip, n_res, n_status)
            worst[key] = max(worst.get(key, 0), top)
            cells.append(f"{mean:.0f} / {top}")
        print(f"  {name:<26}" + "".join(f"{c:>12}" for c in cells))
    print(f"  {'worst step':<26}" + "".join(f"{worst[k]:>12}" for k, *_ in variants))


if __name__ == "__main__":
    sys.exit(main())
