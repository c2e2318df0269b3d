"""The q31 fixed-point variant: scaling and checks (codegen.discrete.qformats), the
generated C against the bit-true model (sim_harness.verify.fixed_reference), the
CMSIS-DSP cross-check, accuracy and decisions against the float references,
saturation at twice the configured range, and the committed generated/fly_safe_q31."""
import copy
import dataclasses
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from codegen.apps.fly_safe import fly_safe_design
from codegen.c.build import FirmwareError, arm_toolchain
from codegen.c.common import write
from codegen.c.build_rules import FLAGS
from codegen.c.q31 import render_fixed
from codegen.config import ConfigError, load_config
from codegen.config.fixedpoint import parse_fixedpoint
from codegen.discrete.qformats import FixedPointError, design_fixed, l1_norm
from sim_harness.verify.equivalence import bench_inputs
from tvcfdi.backends import BACKENDS
from tvcfdi.fly_safe_firmware import generate_fly_safe as generate
from sim_harness.verify.equivalence import DEFAULT_CASES
from sim_harness.verify.fixed_reference import I32_MAX, I32_MIN, FixedLibrary, run_fixed, run_sections

ROOT = Path(__file__).resolve().parent.parent
COMMITTED = ROOT / "generated" / "fly_safe_q31"
PREFIX = "fdi_fly_safe_q31"


@pytest.fixture(scope="module")
def fixed():
    config = load_config(None)
    return design_fixed(fly_safe_design(config), config)


def build(fixed, directory, *defines):
    write(render_fixed(fixed), directory)
    lib = directory / f"lib{PREFIX}.so"
    subprocess.run(["gcc", *FLAGS["strict"], *FLAGS["host"], *defines, "-fPIC", "-shared", "-o", str(lib),
                    str(directory / f"{PREFIX}.c")], check=True)
    return FixedLibrary(lib, fixed, PREFIX)


@pytest.fixture(scope="module")
def library(fixed, tmp_path_factory):
    return build(fixed, tmp_path_factory.mktemp("q31"))


@pytest.fixture(scope="module")
def cases(fixed, library):
    """The three experiments and the Section 6.3 faults, 12 s each (faults from 10 s)."""
    return [BACKENDS["q31"].compare(fixed, library, x, name)
            for name, x in bench_inputs(fixed.design, DEFAULT_CASES, duration=12.0)]


def test_formats_follow_the_bounds(fixed):
    for ax in fixed.axes:
        for q in ax.derived + ax.residuals:
            assert q.headroom_db >= 20 * np.log10(2) - 1e-9, q.name  # the configured 1 bit
            assert sum(abs(v) for row in q.b for v in row) + sum(abs(v) for v in q.a) < 2**32 - 1
            assert 0 <= q.postshift <= 30
            if any(q.a):
                radius = max(abs(np.roots([1.0, -q.a[0] / 2.0 ** (31 - q.postshift),
                                           -q.a[1] / 2.0 ** (31 - q.postshift)])))
                assert 1 - radius > 0.5 * (1 - q.pole_radius)
    # l1 norm of the 50 Hz Butterworth low-pass (overshoot ~4 %, rings a little)
    lp = fixed.design.axes[0].chain.derived[0].section
    assert 1.0 < l1_norm(lp.b[0], lp.a) < 1.2
    kernels = {q.name: q.kernel for q in fixed.axes[0].derived + fixed.axes[0].residuals}
    assert kernels["r2_MA"] == kernels["r1p_MA"] == "32x64"  # poles at |z| = 0.984
    assert kernels["i_ref_lp"] == "q31"


def test_c_is_bit_identical_to_the_model_and_accurate(cases, fixed):
    for c in cases:
        assert c.bit_exact, (c.name, c.first_mismatch)
        assert c.worst < 0.01, (c.name, c.vs_float64)  # 1 % of each threshold
        assert c.decision_diff == 0, (c.name, c.diff_samples)
        assert c.rail_hits == 0, c.name
    from codegen.discrete.qformats import observed_headroom
    assert max(observed_headroom(fixed, [c.run for c in cases]).values()) <= 1.0
    # the faults of Section 6.3 were seen (not only healthy banks)
    fired = [int(((c.run.status >> 8) & 0xFF).max()) for c in cases]
    assert sum(f != 0 for f in fired) >= 4


def test_matches_cmsis_dsp_on_every_single_input_section(fixed, tmp_path, cases):
    dsp = pytest.importorskip("cmsisdsp")
    lib = build(fixed, tmp_path, f"-D{PREFIX.upper()}_ROUND_NEAREST=0")  # CMSIS truncates
    rng = np.random.default_rng(1)
    # full-range random codes, then the simulated step experiment
    noise = np.column_stack([rng.integers(i.lo_code[0], i.hi_code[0] + 1, 3000)
                             for _ in fixed.axes for i in fixed.inputs])
    codes = np.vstack([noise, fixed.codes(fixed.dequantised(cases[0].codes))])
    dev = lib.run(codes)
    model = run_fixed(fixed, codes, rounding="floor")
    assert (dev.signals == model.signals).all() and (dev.residuals == model.residuals).all()
    nsig = len(fixed.design.axes[0].chain.signals)
    nraw = len(fixed.inputs)
    checked = 0
    for k, (ax, fax) in enumerate(zip(fixed.design.axes, fixed.axes)):
        for j, (d, q) in enumerate(zip(ax.chain.derived, fax.derived)):
            if q.kind == "map":         # an input map is no biquad (test_input_maps checks it bit-exact)
                continue
            x = dev.signals[:, k * nsig + ax.chain.signals.index(d.source)].astype(np.int32)
            coefs = np.array(list(q.b[0]) + list(q.a), np.int32)
            if q.kernel == "32x64":
                inst = dsp.arm_biquad_cas_df1_32x64_ins_q31()
                dsp.arm_biquad_cas_df1_32x64_init_q31(inst, 1, coefs, np.zeros(4, np.int64), q.postshift)
                ref = dsp.arm_biquad_cas_df1_32x64_q31(inst, x)
            else:
                inst = dsp.arm_biquad_casd_df1_inst_q31()
                dsp.arm_biquad_cascade_df1_init_q31(inst, 1, coefs, np.zeros(4, np.int32), q.postshift)
                ref = dsp.arm_biquad_cascade_df1_q31(inst, x)
            assert np.array_equal(np.asarray(ref, np.int32), dev.signals[:, k * nsig + nraw + j]), (ax.name, d.name)
            checked += 1
    assert checked == 2 * sum(q.kind != "map" for q in fixed.axes[0].derived)


def test_inputs_at_twice_the_range_are_invalid_and_held(fixed, library):
    n = 400
    hi = np.tile([i.hi_code[0] for i in fixed.inputs], len(fixed.axes))
    codes = np.tile(hi // 2, (n, 1))
    codes[200:260] = 2 * hi
    dev, model = library.run(codes), run_fixed(fixed, codes)
    assert (dev.residuals == model.residuals).all() and (dev.status == model.status).all()
    invalid = (dev.status[:, 0] >> 16) & 0xFF
    assert (invalid[200:260] == (1 << len(fixed.inputs)) - 1).all() and (invalid[:200] == 0).all()
    nsig = len(fixed.design.axes[0].chain.signals)
    raw_cols = [k * nsig + j for k in range(len(fixed.axes)) for j in range(len(fixed.inputs))]
    assert (dev.signals[200:260, raw_cols] == dev.signals[199, raw_cols]).all()  # the readings held
    assert (dev.signals == model.signals).all()   # the filters of held readings go on settling, as modelled


def test_inputs_at_twice_the_range_saturate_cleanly(fixed, tmp_path):
    """Validity widened to 4x the scaling range: codes at 2x the range pass,
    saturate at the input store and never wrap downstream."""
    wide = dataclasses.replace(fixed, inputs=tuple(dataclasses.replace(
        i, lo_code=tuple(4 * v for v in i.lo_code), hi_code=tuple(4 * v for v in i.hi_code)) for i in fixed.inputs))
    lib = build(wide, tmp_path)
    n = 3000
    hi = np.tile([i.hi_code[0] for i in fixed.inputs], len(fixed.axes))
    t = np.arange(n)[:, None]
    codes = 2 * hi * np.where(np.sin(2 * np.pi * t / (400 + 37 * np.arange(hi.size))) >= 0, 1, -1)
    dev, model = lib.run(codes), run_fixed(wide, codes)
    assert (dev.residuals == model.residuals).all() and (dev.signals == model.signals).all()
    nsig = len(fixed.design.axes[0].chain.signals)
    raw_cols = [k * nsig + j for k in range(len(fixed.axes)) for j in range(len(fixed.inputs))]
    raw = dev.signals[:, raw_cols].astype(np.int64)
    assert set(np.unique(raw)) == {I32_MIN, I32_MAX}  # clipped at entry, not wrapped
    # downstream: the float64 design on the saturated inputs (SI), within 1 % of each threshold
    from sim_harness.verify.reference import _residuals, _signals, trim_limits, trim_residuals
    held = raw * np.tile([i.scale for i in fixed.inputs], len(fixed.axes))
    r64, _ = trim_residuals(fixed.design, _residuals(fixed.design, _signals(fixed.design, held, np.float64), np.float64),
                            np.ones(raw.shape, bool), trim_limits(fixed.design, np.float64))   # start-up trims
    thr = np.array([fixed.design.threshold(a, r) for a, _, r in fixed.design.residuals])
    assert (np.abs(dev.residuals * np.tile(fixed.residual_scales(), 2) - r64) / thr).max() < 0.01


def test_section_outputs_saturate_instead_of_wrapping(fixed):
    q = fixed.axes[0].residuals[2]  # r2_MA, 32x64
    gain = dataclasses.replace(q, b=tuple(tuple(v * 64 for v in row) for row in q.b))
    for sec in (gain, dataclasses.replace(gain, kernel="q31")):
        x = np.full(2000, I32_MAX, np.int64)
        y = run_sections([sec], [[x, -x]], "nearest")[:, 0]
        assert y.min() >= I32_MIN and y.max() <= I32_MAX and (y == I32_MAX).any() | (y == I32_MIN).any()


def test_input_lsbs_must_agree_with_the_sensor_tables():
    config = load_config(None)
    bad = copy.deepcopy(config.raw)
    bad["fixedpoint"]["inputs"]["theta"] = 0.001
    with pytest.raises(ConfigError, match=r"\[fixedpoint\].inputs.theta: LSB 0.001 disagrees with"):
        parse_fixedpoint(bad["fixedpoint"], "cfg [fixedpoint]", bad["sensors"])
    assert config.fixedpoint.lsb["y_a"] == 0.064 / 4096


def test_q15_is_refused_with_the_reason():
    with pytest.raises(FirmwareError, match="q15"):
        generate(arith="q15")
    assert issubclass(FixedPointError, ValueError)


@pytest.mark.skipif(arm_toolchain() is None, reason="the committed report carries Cortex-M7 sizes")
def test_regenerated_q31_output_is_byte_identical_to_the_committed_one(tmp_path):
    out = tmp_path / "out"
    summary = generate(out=out, log=lambda m: None, arith="q31")
    assert summary.bit_exact and summary.worst < 0.01
    assert all(c.decision_diff == 0 and c.rail_hits == 0 for c in summary.cases)
    def tree(d):
        return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*"))
                if p.is_file() and "build" not in p.relative_to(d).parts}
    new, old = tree(out), tree(COMMITTED)
    stale = sorted(n for n in set(new) | set(old) if new.get(n) != old.get(n))
    assert not stale, (f"generated/fly_safe_q31 is stale in {stale}: run `generate-firmware --arith q31` "
                       "and commit generated/fly_safe_q31")
    shutil.rmtree(out)
