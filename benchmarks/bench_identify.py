"""Benchmark: identification from 60 s logs (current-loop and mechanical
tests, bench noise and disturbances on), wall time against a baseline in the
same run: the same current-loop output-error fit with the model simulated by
``scipy.signal.lsim`` (continuous-time, interpolating) instead of the exact
ZOH difference equation (``lfilter``). Target: < 30 s per identification.

    python3 benchmarks/bench_identify.py

It also prints, per identifiable quantity, the errors against the truth
mapping, noise-free and noisy (seed 0; the recipes' defaults: current loop
12 s with the rotor blocked, mechanical 48 s), and the fault-free residual
RMS ratios (identified / true parameters) on the full step, sine and
mission experiments. ``python3 benchmarks/bench_identify.py accuracy`` prints
only the errors (about a minute).
"""
import sys
import time
from pathlib import Path

import numpy as np
from scipy import signal

from codegen.identify import estimators as idf
from tvcfdi.identification import experiments as ident

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))


def baseline_current_loop(log, axis="pitch", K_p=2.5):
    u = np.asarray(log[f"{axis}.i_cmd"], float)
    y = np.asarray(log[f"{axis}.i_meas_1_raw"], float)
    t = np.asarray(log["time"], float)

    def resid(p):
        L, R, Ki, b = p
        _, yy, _ = signal.lsim(([K_p, Ki], [L, R + K_p, Ki]), u, t)
        return yy + (b - 1.0) - y

    vals, _, _, sol = idf.fit_output_error(resid, ["L_m", "R_m", "K_i", "offset"], [1e-3, 0.5, 2000.0, 1.0])
    return vals, sol.nfev


def main():
    cl = ident.simulate_experiment("current_loop", duration_s=60.0, seed=3)
    mech = ident.simulate_experiment("mechanical", duration_s=60.0, seed=3)
    t0 = time.perf_counter()
    r = idf.identify_current_loop(cl)
    t_cl = time.perf_counter() - t0
    t0 = time.perf_counter()
    rm = idf.identify_mechanical(mech)
    t_m = time.perf_counter() - t0
    t0 = time.perf_counter()
    vb, nb = baseline_current_loop(cl)
    t_b = time.perf_counter() - t0
    print(f"current loop, 60 s log ({cl['time'].size} rows): {t_cl:.2f} s, {r.cost_evaluations} evaluations; "
          f"L_m {r.estimates['L_m'].value:.4g}, R_m {r.estimates['R_m'].value:.4g}, K_i {r.estimates['K_i'].value:.4g}")
    print(f"baseline (lsim model, same fit): {t_b:.2f} s, {nb} evaluations; "
          f"L_m {vb[0]:.4g}, R_m {vb[1]:.4g}, K_i {vb[2]:.4g}; ratio baseline/ours {t_b / t_cl:.1f}x")
    print(f"mechanical, 60 s log ({mech['time'].size} rows): {t_m:.2f} s, {rm.cost_evaluations} evaluations "
          f"(target < 30 s: {'met' if max(t_cl, t_m) < 30 else 'NOT met'})")
    accuracy()
    rms_ratios()


def accuracy():
    """Relative error (%) of every identified quantity, the recipes' defaults, seed 0."""
    from test_identify import HELD, mechanical_errors

    from sim_harness.sim.config import load_config as sim_config

    tr = ident.current_loop_truth(sim_config(None, HELD))
    for noise in (False, True):
        r = idf.identify_current_loop(ident.simulate_experiment("current_loop", noise=noise, overrides=HELD))
        print(f"current loop {'noisy     ' if noise else 'noise-free'}: "
              + ", ".join(f"{n} {100 * (r.estimates[n].value / tr[n] - 1):+.3f} % "
                          f"(1-sigma {100 * r.estimates[n].rel_std:.2f} %)" for n in ("L_m", "R_m", "K_i")))

    t = ident.mechanical_truth()
    known = {k: t[k] for k in ("k_e", "L_a", "J_e")}
    for noise in (False, True):
        r = idf.identify_mechanical(ident.simulate_experiment("mechanical", noise=noise), known=known)
        err = mechanical_errors(r)
        print(f"mechanical {'noisy     ' if noise else 'noise-free'}: "
              + ", ".join(f"{n} {100 * e:+.3f} %" for n, e in err.items())
              + f"; b_e 1-sigma {100 * r.estimates['b_e'].rel_std:.2f} %")


def rms_ratios():
    """Fault-free residual RMS, identified / true parameters, full experiments."""
    import tempfile
    from pathlib import Path

    from test_identify import _identify_to

    from sim_harness.sim.simulator import simulate

    with tempfile.TemporaryDirectory() as d:
        out, truth = _identify_to(Path(d), True, ident.mechanical_truth()["J_e"])
        logs = {e: simulate(experiment=e, seed=0) for e in ("step", "sine", "mission")}
        a, b = ident.residual_rms(out, logs), ident.residual_rms(truth, logs)
    for e in logs:
        print(f"residual RMS ratio {e:8s}: " + ", ".join(f"{r} {a[e][r] / b[e][r]:.3f}" for r in a[e]))


if __name__ == "__main__":
    accuracy() if sys.argv[1:] == ["accuracy"] else main()
