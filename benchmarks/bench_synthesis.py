"""Synthesis and analysis speed (printed figures, not a timed test).

    python3 benchmarks/bench_synthesis.py

1. The complete default Fly Safe bank (power stage + mechanical + Eq. 15
   variant, pitch and yaw), cold: a fresh interpreter, imports included.
   Target: under 5 s on this 2-core machine.
2. ``achievable_specs`` on a 4-state, 8-fault model (target: under 20 s),
   against the independent transfer-matrix oracle of the tests as the
   baseline in the same run (ratio printed).
3. Growth of ``achievable_specs`` time with states and faults.
4. The spec search at scale: a random stable 10-state model with structured
   faults (actuator faults on states and state differences, sensor faults
   on outputs), 8 to 16 faults: the closure search (default) against the
   enumeration of every row (``method="enumerate"``, the method before the
   closure search) in the same run, up to 12 faults (``--quick``: up to 10).
   Targets: 12 faults within 20 s, 16 within 60 s.
"""
import random
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

COLD = """
import time; t0 = time.perf_counter()
from codegen.config import load_config
from codegen.apps.fly_safe import fly_safe_banks
banks = fly_safe_banks(load_config())
n = sum(len(b) for kinds in banks.values() for b in kinds.values())
print(n, time.perf_counter() - t0)
"""


def chain_model(n_states, n_faults):
    """A chain of first-order lags with a disturbance at the input: outputs are
    every state; faults alternate between actuator (state) and sensor ones."""
    from codegen import FDIModel

    A = [[-(i + 1) if i == j else (1 if i == j + 1 else 0) for j in range(n_states)]
         for i in range(n_states)]
    Bu = [[1]] + [[0]] * (n_states - 1)
    Bd = [[1]] + [[0]] * (n_states - 1)
    Bf = [[1 if (j % 2 == 0 and (j // 2) % n_states == i) else 0 for j in range(n_faults)]
          for i in range(n_states)]
    C = [[1 if i == j else 0 for j in range(n_states)] for i in range(n_states)]
    Df = [[1 if (j % 2 == 1 and (j // 2) % n_states == i) else 0 for j in range(n_faults)]
          for i in range(n_states)]
    return FDIModel.from_ss(A, Bu, Bd, Bf, C, Df=Df, name=f"chain{n_states}x{n_faults}")


def random_structured_model(n_states, n_faults, n_outputs=6, seed=1):
    """Random stable A (Gershgorin: each diagonal entry below minus its row's
    off-diagonal sum), a control at x1, a disturbance at the middle state,
    outputs a spread subset of the states; faults: one sensor fault per
    output, the others actuator faults on one state or on the difference of
    two neighbours (as in Yuan et al.)."""
    from codegen import FDIModel

    rng = random.Random(seed)
    A = [[rng.choice([0, 0, 1, -1, 2]) if abs(i - j) in (1, 2) else 0 for j in range(n_states)]
         for i in range(n_states)]
    for i in range(n_states):
        A[i][i] = -(sum(abs(x) for x in A[i]) + rng.randint(1, 3))
    Bu = [[1 if i == 0 else 0] for i in range(n_states)]
    Bd = [[1 if i == n_states // 2 else 0] for i in range(n_states)]
    n_sensor = min(n_outputs, n_faults // 2)
    n_act = n_faults - n_sensor
    Bf = [[0] * n_faults for _ in range(n_states)]
    for j in range(n_act):
        Bf[j % n_states][j] = 1
        if j >= n_states or rng.random() < 0.3:
            Bf[(j + 1) % n_states][j] = -1
    C = [[1 if j == (i * n_states) // n_outputs else 0 for j in range(n_states)]
         for i in range(n_outputs)]
    Df = [[1 if j - n_act == i else 0 for j in range(n_faults)] for i in range(n_outputs)]
    return FDIModel.from_ss(A, Bu, Bd, Bf, C, Df=Df, name=f"random{n_states}x{n_faults}")


def timed(fn, *args, **kw):
    t = time.perf_counter()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t


def main():
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", COLD], capture_output=True, text=True,
                         check=True, cwd=ROOT).stdout.split()
    wall = time.perf_counter() - t0
    print(f"default Fly Safe bank, cold: {out[0]} filters; {float(out[1]):.2f} s from first import, "
          f"{wall:.2f} s with interpreter start (target 5 s: {wall / 5:.2f} of budget)")

    from codegen import achievable_specs
    import fdi_oracle

    m = chain_model(4, 8)
    specs, t_ours = timed(achievable_specs, m)
    print(f"achievable_specs, 4 states x 8 faults: {len(specs)} achievable rows of 255 in "
          f"{t_ours:.2f} s (target 20 s)")
    small = chain_model(3, 5)
    (_, t_small), (oracle, t_oracle) = timed(achievable_specs, small), timed(fdi_oracle.achievable, small)
    agree = {tuple(r) for r in achievable_specs(small).tolist()} == oracle
    print(f"baseline (transfer-matrix Toeplitz oracle), 3 states x 5 faults: {t_oracle:.2f} s vs "
          f"{t_small:.3f} s parity-space: ratio {t_oracle / t_small:.0f}x, results agree: {agree}")

    print("growth of achievable_specs (seconds):")
    print("  states\\faults " + " ".join(f"{f:>7}" for f in (2, 4, 6, 8)))
    for n in (2, 4, 6):
        row = [timed(achievable_specs, chain_model(n, f))[1] for f in (2, 4, 6, 8)]
        print(f"  {n:>13} " + " ".join(f"{t:7.2f}" for t in row))

    quick = "--quick" in sys.argv
    print("spec search, random stable 10-state model, 6 outputs, structured faults (seconds):")
    print("  faults  rows   closure  enumerate (every row)")
    for nf in (8, 10, 12, 14, 16):
        m = random_structured_model(10, nf)
        specs, t_closure = timed(achievable_specs, m)
        line = f"  {nf:>6} {len(specs):>5} {t_closure:9.2f}"
        if nf <= (10 if quick else 12):
            old, t_old = timed(achievable_specs, m, method="enumerate")
            line += f"  {t_old:9.2f} (agree: {old.tolist() == specs.tolist()})"
        target = {12: 20, 16: 60}.get(nf)
        print(line + (f"   target {target} s" if target else ""))


if __name__ == "__main__":
    main()
