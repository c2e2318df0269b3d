"""The q31 and float32 FDI on the target's instruction set (unicorn
Cortex-M7), every sample bit for bit against the host references, on the
sine run with the Section 6.3 faults compressed into 4 s."""
from pathlib import Path

import numpy as np
import pytest
from test_transport_cases import sine_with_faults

from codegen.config import load_config
from codegen.apps.fly_safe import fly_safe_design
from codegen.discrete.evaluation import status_field
from codegen.discrete.qformats import design_fixed
from sim_harness.verify.fixed_reference import run_fixed
from sim_harness.verify.m7_emulator import run_on_m7
from sim_harness.verify.reference import run_float32

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def case():
    config = load_config()
    design = fly_safe_design(config)
    x = sine_with_faults(4.0)
    n_res = sum(len(b.sections) for a in design.axes for b in a.banks)
    n_status = sum(len(a.banks) for a in design.axes)
    return config, design, x, n_res, n_status


def assert_bits(a, b):
    assert a.shape == b.shape
    assert np.array_equal(a.view(np.uint32), np.ascontiguousarray(b).view(np.uint32))


def test_q31_on_the_emulated_m7_equals_the_bit_true_model(case):
    config, design, x, n_res, n_status = case
    fixed = design_fixed(design, config)
    codes = fixed.codes(x).astype(np.int32)
    res, status, _, _ = run_on_m7(ROOT / "generated" / "fly_safe_q31", "fdi_fly_safe_q31", codes, n_res, n_status)
    ref = run_fixed(fixed, codes)
    assert_bits(res, np.asarray(ref.residuals, np.int32))
    assert np.array_equal(status, np.asarray(ref.status, np.uint32))
    # the faults really were in the run: some bank isolated something
    assert (status_field(status, "state") == 2).any()


def test_float32_on_the_emulated_m7_equals_the_float32_reference(case):
    _, design, x, n_res, n_status = case
    x32 = x.astype(np.float32)
    res, status, _, _ = run_on_m7(ROOT / "generated" / "fly_safe", "fdi_fly_safe", x32, n_res, n_status)
    ref = run_float32(design, x32)
    assert_bits(res, np.asarray(ref.residuals, np.float32))
    assert np.array_equal(status, np.asarray(ref.status, np.uint32))
