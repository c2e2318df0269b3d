"""What the diagnosis tolerates of a parameter record, against the configured
``[fdi.update_limits]`` (docs/update.md, plausibility limits).

A record moves the FDI's model away from the bench it was identified on, as
a mismatched bench moves away from the model (campaigns/mismatch.toml,
mismatch_envelope.toml). Measured directly here: fault-free runs of the
identified bench (the mismatch campaigns' profiles - the default sine, the
+-9 deg steps and sine - both axes moving), through the generated FDI whose
residual coefficients were recomputed by the on-target update (host C,
``fdi_fly_safe_update_apply``, bit-identical to the target's) from the
identified values with one parameter moved by a relative ``d`` on both axes.

A record *holds* when, on every fault-free run, no bank alarms (detected,
isolated, not isolable) after the warm-up and no persistence counter climbs
above ``level`` of its persistence (the post-update check's level,
``[fdi.update_check]``), and every fault of the Section 6.3 scenarios
(scenarios/*.toml, on the sine) that the identified values detect and
isolate is still detected and isolated within 1 s, with no false alarm
(tvcfdi.campaign.metrics): a record must neither raise false alarms nor
blind the FDI. Per parameter the coefficients depend on and per side, the
largest ``d`` of a grid that holds; then every run at each configured limit.

    python3 benchmarks/bench_update_limits.py [--seeds 1] [--duration 20]
"""
from __future__ import annotations

import argparse
import ctypes
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from codegen.apps.fly_safe import fly_safe_design  # noqa: E402
from codegen.c.float32 import FLAGS  # noqa: E402
from codegen.c.update import parameter_limits  # noqa: E402
from codegen.config import AXIS_PARAMETERS, load_config  # noqa: E402
from codegen.discrete import coefficients  # noqa: E402
from codegen.discrete.evaluation import DETECTED, ISOLATED, NOT_ISOLABLE, status_field  # noqa: E402
from sim_harness.sim.faults import load_scenario  # noqa: E402
from sim_harness.sim.simulator import simulate  # noqa: E402
from sim_harness.verify.reference import firmware_inputs  # noqa: E402
from sim_harness.verify.transports.node_build import FDI_DIR  # noqa: E402
from tvcfdi.campaign.metrics import bank_views, evaluate_run  # noqa: E402

#: relative moves tried, smallest first
GRID = (0.001, 0.002, 0.005, 0.01, 0.02, 0.03, 0.05, 0.1, 0.2, 0.3, 0.5)
#: the mismatch campaigns' profiles: (experiment, profile parameters)
PROFILES = (("sine", None), ("step", {"amplitudes_deg": [8.5, 9.0, 8.5, 9.0]}), ("sine", {"amplitude_deg": 9.0}))
#: the Section 6.3 faults (each scenario's own experiment and duration)
SCENARIOS = ("ps_unit_then_sensor1.toml", "ps_second_sensor.toml", "ma_beta_then_ya.toml", "ma_theta_4rev.toml")

RUNNER = r"""
#include <string.h>
#include "fdi_fly_safe_update.h"
static fdi_fly_safe_t fdi;
static fdi_fly_safe_update_t upd;
/* n samples with every axis's coefficients recomputed from p (N_AXES x N_PARAMS doubles);
 * peak[] = the largest persistence counter of every residual after `warm` samples. 0, or 1 + the refusal. */
int run_with(const double *p, const float *raw, unsigned n, unsigned warm, uint32_t *status, unsigned *peak)
{
    unsigned a, k, i;
    fdi_fly_safe_init(&fdi);
    fdi_fly_safe_update_init(&upd);
    for (a = 0; a < FDI_FLY_SAFE_N_AXES; ++a) {
        fdi_fly_safe_params_t q;
        unsigned r;
        memcpy(&q, p + a * FDI_FLY_SAFE_N_PARAMS, sizeof q);
        r = fdi_fly_safe_update_apply(&upd, a, &q);
        if (r != FDI_FLY_SAFE_UPDATE_APPLIED) return (int)r + 1;
    }
    memset(peak, 0, sizeof(unsigned) * FDI_FLY_SAFE_N_RESIDUALS_TOTAL);
    for (k = 0; k < n; ++k) {
        float res[FDI_FLY_SAFE_N_RESIDUALS_TOTAL];
        fdi_fly_safe_step_with(&fdi, fdi_fly_safe_update_begin_step(&upd), raw + k * FDI_FLY_SAFE_N_INPUTS_TOTAL,
                               res, status + k * FDI_FLY_SAFE_N_STATUS_TOTAL);
        for (a = 0; k >= warm && a < FDI_FLY_SAFE_N_AXES; ++a)
            for (i = 0; i < FDI_FLY_SAFE_N_RESIDUALS; ++i)
                if (fdi.axis[a].count[i] > peak[a * FDI_FLY_SAFE_N_RESIDUALS + i])
                    peak[a * FDI_FLY_SAFE_N_RESIDUALS + i] = fdi.axis[a].count[i];
    }
    return 0;
}
"""


def runner():
    d = Path(tempfile.mkdtemp())
    (d / "runner.c").write_text(RUNNER)
    lib = d / "librunner.so"
    subprocess.run(["gcc", *FLAGS["host"], "-fPIC", "-shared", "-I", str(FDI_DIR), "-o", str(lib), str(d / "runner.c"),
                    str(FDI_DIR / "fdi_fly_safe.c"), str(FDI_DIR / "fdi_fly_safe_update.c"), "-lm"], check=True)
    return ctypes.CDLL(str(lib))


class Bench:
    """Fault-free and faulty inputs and the FDI runner: :meth:`verdict` of a record."""

    def __init__(self, design, seeds, duration, level):
        self.design, self.level_limit = design, level
        self.lib = runner()
        self.names = list(AXIS_PARAMETERS)
        self.base = [dict(ax.parameters) for ax in design.axes]
        self.persistence = np.array([lim.persistence for ax in design.axes for b in ax.banks for lim in b.limits])
        self.warm = design.settings.settle_samples
        self.banks = bank_views(design)
        self.runs = []              # (name, inputs, faults or None)
        for exp, prof in PROFILES:
            for seed in range(100, 100 + seeds):
                log = simulate(None, experiment=exp, seed=seed, duration=duration, progress=False,
                               profile_params=prof, axes=("pitch", "yaw"))
                self.runs.append((f"{exp} {prof or ''} seed {seed}", self._inputs(log), None))
        for name in SCENARIOS:
            scen = load_scenario(ROOT / "scenarios" / name)
            log = simulate(None, scenario=scen, seed=100, progress=False)
            self.runs.append((name, self._inputs(log), scen.faults))
        self.caught = self._caught(self._outputs({}))

    def _inputs(self, log):
        return np.ascontiguousarray(firmware_inputs(self.design, log), np.float32)

    def _outputs(self, scale):
        """[(status, counter peaks) per run] with the identified values times ``scale``; None if refused."""
        p = np.array([[b[n] * scale.get(n, 1.0) for n in self.names] for b in self.base], np.float64)
        out = []
        for _, x, _ in self.runs:
            n = x.shape[0]
            status = np.empty((n, len(self.design.banks)), np.uint32)
            peak = np.empty(len(self.persistence), np.uint32)
            r = self.lib.run_with(p.ctypes.data_as(ctypes.c_void_p), x.ctypes.data_as(ctypes.c_void_p), n,
                                  self.warm, status.ctypes.data_as(ctypes.c_void_p),
                                  peak.ctypes.data_as(ctypes.c_void_p))
            if r:
                return None
            out.append((status, peak))
        return out

    def _caught(self, outputs):
        """Per faulty run, the labels of the faults detected and isolated (no false alarm in it)."""
        caught = {}
        for (name, x, faults), (status, _) in zip(self.runs, outputs):
            if faults is None:
                continue
            m = evaluate_run(self.banks, np.zeros((x.shape[0], len(self.persistence)), np.float32), status, faults,
                             self.design.sample_time, self.warm)
            caught[name] = ({f["label"] for f in m["faults"] if f["detect_ms"] is not None
                             and f["isolate_ms"] is not None}, len(m["false_alarms"]))
        return caught

    def verdict(self, scale):
        """(alarm samples on the fault-free runs, worst counter level / persistence
        there, faults lost or false alarms in the faulty runs) of the identified
        values times ``scale`` {name: factor}; None if the update refuses them."""
        outputs = self._outputs(scale)
        if outputs is None:
            return None
        alarms, worst = 0, 0.0
        for (_, _, faults), (status, peak) in zip(self.runs, outputs):
            if faults is not None:
                continue
            s = status_field(status[self.warm:], "state")
            alarms += int(((s == DETECTED) | (s == ISOLATED) | (s == NOT_ISOLABLE)).any(axis=1).sum())
            worst = max(worst, float((peak / self.persistence).max()))
        lost = []
        for name, (got, false) in self._caught(outputs).items():
            want, _ = self.caught[name]
            lost += [f"{name}: {f} lost" for f in sorted(want - got)]
            lost += [f"{name}: {false} false alarm(s)"] if false else []
        return alarms, worst, lost

    def holds(self, scale):
        got = self.verdict(scale)
        return got is not None and got[0] == 0 and got[1] <= self.level_limit and not got[2]


def used_parameters(design):
    """Parameters the residual coefficients depend on (a 10 % move changes the float32 table)."""
    ax = design.axes[0]
    base = dict(ax.parameters)
    tb0, ta0, _ = coefficients.float32_table(ax.update, base)
    out = []
    for n in ax.update.inputs:
        tb, ta, _ = coefficients.float32_table(ax.update, dict(base, **{n: base[n] * 1.1}))
        if tb is None or tb.tobytes() != tb0.tobytes() or ta.tobytes() != ta0.tobytes():
            out.append(n)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=1, help="seeds per profile, from 100 (default 1)")
    ap.add_argument("--duration", type=float, default=20.0, help="s per run (default 20)")
    args = ap.parse_args(argv)
    cfg = load_config()
    design = fly_safe_design(cfg)
    check = cfg.required("fdi").update_check
    bench = Bench(design, args.seeds, args.duration, check["level"])
    print(f"{len(PROFILES) * args.seeds} fault-free runs of {args.duration:g} s, both axes moving, and "
          f"{len(SCENARIOS)} Section 6.3 scenarios; a record holds with no alarm and every persistence counter "
          f"<= {check['level']:g} of its persistence on the first, every fault still detected and isolated and "
          "no false alarm on the others")
    alarms, worst, _ = bench.verdict({})
    print(f"identified values: {alarms} alarm samples, worst counter level {worst:.2f}; faults detected and "
          f"isolated: {', '.join(f'{k}: {sorted(v[0])}' for k, v in bench.caught.items())}")
    used = used_parameters(design)
    print(f"parameters the coefficients depend on: {', '.join(used)} "
          f"(the others change no residual: {', '.join(n for n in AXIS_PARAMETERS if n not in used)})")
    rel = design.settings.update_limits
    print(f"{'param':<6} {'tolerated -':>12} {'tolerated +':>12} {'configured':>18}")
    for n in used:
        sides = []
        for sign in (-1, 1):
            ok = 0.0
            for d in GRID:
                if not bench.holds({n: 1 + sign * d}):
                    break
                ok = d
            sides.append(f"{'>=' if ok == GRID[-1] else ''}{sign * ok * 100:+.1f} %")
        lo, hi = rel[n]
        print(f"{n:<6} {sides[0]:>12} {sides[1]:>12} {f'[{lo * 100:+.1f}, {hi * 100:+.1f}] %':>18}")
    print("every run at the configured limits (one parameter at a time, both axes):")
    limits = [parameter_limits([(m, dict(ax.parameters)[m]) for m in AXIS_PARAMETERS], rel) for ax in design.axes]
    for i, n in enumerate(AXIS_PARAMETERS):
        for side in (1, 2):
            v = limits[0][i][side]
            scale = {n: v / bench.base[0][n]} if bench.base[0][n] else {}
            got = bench.verdict(scale)
            print(f"  {n:<5} {'lo' if side == 1 else 'hi'} x {scale.get(n, 1.0):.4g}: "
                  + ("refused by the update" if got is None else
                     f"{got[0]} alarm samples, level {got[1]:.2f}; {'; '.join(got[2]) or 'every fault caught'}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
