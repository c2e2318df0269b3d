"""Shared inputs of the transport tests: the sine experiment with the
Section 6.3 faults, compressed into a few seconds."""
from __future__ import annotations

import functools

SECTION_6_3 = """
[scenario]
name = "section_6_3_short"
description = "Section 6.3 bias faults, onsets compressed for a short run"
experiment = "sine"
mode = "virtual"

[[fault]]
axis = "pitch"
signal = "power_unit"
type = "bias"
magnitude = 3.0
unit = "A"
start_s = 1.0
label = "f1_PS"

[[fault]]
axis = "pitch"
signal = "i_meas_1"
type = "bias"
magnitude = 3.0
unit = "A"
start_s = 2.0
label = "f2_PS"

[[fault]]
axis = "yaw"
signal = "beta"
type = "bias"
magnitude = 2.0
unit = "deg"
start_s = 1.5
label = "f2_MA"

[[fault]]
axis = "yaw"
signal = "y_a"
type = "bias"
magnitude = 15.0
unit = "mm"
start_s = 3.0
label = "f3_MA"
"""


@functools.lru_cache(maxsize=None)
def sine_with_faults(duration=5.0, tmpdir="/tmp", scenario=SECTION_6_3):
    """(n, n_raw) firmware inputs of the short Section 6.3 sine run (or of
    another ``scenario`` text)."""
    import tempfile
    from pathlib import Path

    from codegen.config import load_config
    from codegen.apps.fly_safe import fly_safe_design
    from sim_harness.sim.simulator import simulate
    from sim_harness.verify.reference import firmware_inputs
    path = Path(tempfile.mkdtemp(dir=tmpdir)) / "section_6_3_short.toml"
    path.write_text(scenario)
    design = fly_safe_design(load_config())
    log = simulate(None, experiment="sine", scenario=path, duration=duration, progress=False)
    return firmware_inputs(design, log)
