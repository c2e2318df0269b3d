"""The per-axis and per-bank entry points of the generated C (float32 and
q31) compute exactly what the whole-FDI step computes, sample for sample."""
import subprocess
from pathlib import Path

import numpy as np
import pytest
from test_transport_cases import sine_with_faults

from codegen.c.build_rules import FLAGS
from codegen.config import load_config
from codegen.apps.fly_safe import fly_safe_design
from codegen.discrete.qformats import design_fixed

ROOT = Path(__file__).resolve().parent.parent

DRIVER = r"""
#include <stdio.h>
#include <string.h>
#include "{p}.h"
/* whole step vs axis steps vs preprocess + bank steps, on rows of stdin */
int main(void)
{{
    static {p}_t whole;
    static {p}_axis_state_t axis[{P}_N_AXES], bank[{P}_N_AXES];
    {t} raw[{P}_N_INPUTS_TOTAL];
    {t} r1[{P}_N_RESIDUALS_TOTAL], r2[{P}_N_RESIDUALS_TOTAL], r3[{P}_N_RESIDUALS_TOTAL];
    uint32_t s1[{P}_N_STATUS_TOTAL], s2[{P}_N_STATUS_TOTAL], s3[{P}_N_STATUS_TOTAL];
    unsigned long n = 0, bad = 0;
    {p}_init(&whole);
{axis_init}
    while (fread(raw, sizeof raw, 1, stdin) == 1) {{
        {p}_step(&whole, raw, r1, s1);
{axis_step}
        bad += memcmp(r1, r2, sizeof r1) != 0 || memcmp(s1, s2, sizeof s1) != 0
            || memcmp(r1, r3, sizeof r1) != 0 || memcmp(s1, s3, sizeof s1) != 0;
        n++;
    }}
    printf("%lu %lu\n", n, bad);
    return bad != 0;
}}
"""


def driver(prefix, c_type, design):
    P = prefix.upper()
    inits, steps = [], []
    if any(d.role == "map" and d.section.cross for d in design.axes[0].chain.derived):
        steps += [f"        {prefix}_partners(axis);", f"        {prefix}_partners(bank);"]
    for k, ax in enumerate(design.axes):
        a = ax.name
        inits.append(f"    {prefix}_{a}_init(&axis[{k}]);")
        inits.append(f"    {prefix}_{a}_init(&bank[{k}]);")
        steps.append(f"        {prefix}_{a}_step(&axis[{k}], &raw[{k} * {P}_N_RAW], &r2[{k} * {P}_N_RESIDUALS], "
                     f"&s2[{k} * {P}_N_BANKS]);")
        steps.append(f"        {prefix}_{a}_preprocess(&bank[{k}], &raw[{k} * {P}_N_RAW]);")
        offset = 0
        for j, b in enumerate(ax.banks):
            steps.append(f"        s3[{k} * {P}_N_BANKS + {j}] = {prefix}_{a}_{b.name}_step(&bank[{k}], "
                         f"&r3[{k} * {P}_N_RESIDUALS + {offset}]);")
            offset += len(b.sections)
    return DRIVER.format(p=prefix, P=P, t=c_type, axis_init="\n".join(inits), axis_step="\n".join(steps))


@pytest.mark.parametrize("variant", ["float32", "q31"])
def test_axis_and_bank_entry_points_equal_the_whole_step(tmp_path, variant):
    config = load_config()
    design = fly_safe_design(config)
    x = sine_with_faults(4.0)
    if variant == "float32":
        src, prefix, c_type, rows = ROOT / "generated" / "fly_safe", "fdi_fly_safe", "float", x.astype(np.float32)
    else:
        src, prefix, c_type = ROOT / "generated" / "fly_safe_q31", "fdi_fly_safe_q31", "int32_t"
        rows = design_fixed(design, config).codes(x).astype(np.int32)
    main = tmp_path / "main.c"
    main.write_text(driver(prefix, c_type, design))
    exe = tmp_path / "api"
    subprocess.run(["gcc", *FLAGS["strict"], *FLAGS["host"], "-I", str(src), "-o", str(exe), str(main),
                    str(src / f"{prefix}.c"), "-lm"], check=True)
    out = subprocess.run([str(exe)], input=np.ascontiguousarray(rows).tobytes(), capture_output=True, check=False)
    n, bad = (int(v) for v in out.stdout.split())
    assert (n, bad) == (rows.shape[0], 0) and out.returncode == 0
