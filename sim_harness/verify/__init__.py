"""Verification of generated C: the Python references (float32, float64,
bit-true q31), device loading, the equivalence runs, the Cortex-M7 emulator,
the framed transports, threshold calibration and identification experiments.
Imports :mod:`sim_harness.sim` and the generator layers of :mod:`codegen`."""
