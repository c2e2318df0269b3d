"""``tvcfdi generate``: a user's model -> verified C, by the same pipeline as
the Fly Safe firmware (:func:`tvcfdi.pipeline.generate`).

    tvcfdi generate --model MODEL.toml --spec ROWS [--weak | --freqs F,...]
                    [--poles P] [--config FDI.toml] [--arith float32|q31] --out DIR

1. load the model (docs/model-format.md), synthesise one bank with a
   residual per spec row (:func:`codegen.fdi.synthesis.synthesize`);
2. the FDI configuration (docs/generate.md); what it leaves out is derived
   by the rules below, and the report says which;
3. simulate the model itself (:mod:`codegen.fdi.simulation`): controls and
   disturbances excited by seeded multisines, one run fault-free and one per
   fault with that fault stepping on half-way;
4. the pipeline: design, render, build, C bit-exact against the float32
   Python reference on those runs; then the observed fault signature (which
   residuals fire after each fault's onset) must equal the spec and the
   fault-free run must raise no alarm.

The C contract: inputs are the model's outputs, then its controls, in file
order, SI, float32 (``FDI_<NAME>_N_INPUTS_TOTAL`` per step), each read as
given (an output's ``source``/``source_tf`` document where it comes from; the
C does not recompute it). One axis, named after the model, and one bank
(:data:`BANK`): one status word (``FDI_<NAME>_N_STATUS_TOTAL``).

Derivation rules (each used only when the configuration is silent; the
table in docs/generate.md):

* sample rate: the 1-2-5 rate at least :data:`RATE_FACTOR` x the fastest pole
  frequency of the model and of the residual filters (|p| / 2 pi);
* warm-up (``inhibit_samples``): 5 slowest filter time constants;
* simulation: 2 x (5 filter + 10 model time constants of the slowest stable
  poles), :data:`MIN_SAMPLES` to :data:`MAX_SAMPLES` samples; with an unstable
  mode, short enough that it grows at most :data:`MAX_GROWTH`-fold, at a rate
  raised to keep :data:`MIN_SAMPLES`; multisine amplitude 1 SI;
* test fault size: its largest effect on an output :data:`FAULT_EFFECT` of that
  output's fault-free peak, raised until every residual that must detect it
  holds 2.5 x its least threshold (:func:`size_test_faults`);
* least threshold: :data:`MARGIN` x the fault-free float64 peak after the
  warm-up, at least 2 x the float32 rounding / 1 %, and :data:`MARGIN` x the
  leakage of the faults it decouples (:func:`required_threshold`);
* threshold: half the smallest level the residual holds for a persistence
  window after the onset of a fault it must detect (the fault part: faulty
  run minus fault-free run); an error naming the residual if that is not
  above the least threshold;
* persistence: 5 ms (at least one sample);
* input ranges: any finite float32; for q31, +-2 x the simulated peak rounded
  up to 1-2-5, and a 16-bit LSB over that range (``[fixedpoint.inputs]``).
"""
from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
from scipy.ndimage import minimum_filter1d

from tvcfdi import pipeline
from codegen.c.build_rules import ACCURACY_LIMIT
from codegen.c.build import FirmwareError
from codegen.c.output import check_writable
from codegen.config import FLOAT32_MAX, MAX_SAMPLE_RATE_HZ, ConfigError, load_model_config
from codegen.config.fdi import MAX_PERSISTENCE, ResidualLimits, check_rate
from codegen.config.values import below_nyquist
from codegen.discrete.design import design_firmware
from codegen.discrete.evaluation import (MAX_FAULTS_PER_BANK, MAX_RAW_INPUTS_PER_AXIS, MAX_RESIDUALS_PER_BANK,
                                         status_field)
from codegen.fdi.model import ModelError
from codegen.fdi.model_file import load_model_file
from codegen.fdi.simulation import (excitation, numeric_state_space, simulate_linear, step_fault,
                                    unstable_rate)
from codegen.fdi.approximate import afd_synthesize
from codegen.fdi.synthesis import synthesize
from sim_harness.verify.reference import run_float32, run_float64

BANK = "bank"
RATE_FACTOR = 20
MAX_SAMPLES = 200_000
MIN_SAMPLES = 4000
#: largest growth of an unstable mode over a verification run
MAX_GROWTH = 1e6
MARGIN = 2.0
PERSISTENCE_S = 0.005
#: default test-fault size: its largest effect on an output, as a fraction of that output's fault-free peak
FAULT_EFFECT = 0.1
TOOL = "tvcfdi generate"


def _nice_up(x):
    """Smallest 1-2-5 x 10^k >= x."""
    k = math.floor(math.log10(x))
    for m in (1, 2, 5, 10):
        if m * 10**k >= x * (1 - 1e-12):
            return float(m * 10**k)
    return float(10 ** (k + 1))


def _pole_magnitudes(model, bank):
    """(|p| of the model's nonzero poles, Re(p) of its stable ones, |p| of the filter poles), rad/s."""
    A = numeric_state_space(model)[0]
    plant = np.linalg.eigvals(A) if A.size else np.array([])
    filt = np.concatenate([np.roots(f.numeric()[1]) for f in bank] or [np.array([])])
    mags = np.abs(np.concatenate([plant, filt]))
    stable = np.concatenate([-plant.real[plant.real < -1e-12], -filt.real[filt.real < -1e-12]])
    return mags[mags > 1e-12], stable


def default_rate(model, bank, lowpass_hz=0.0):
    """Sample rate (Hz) by the rule of the module docstring (1 kHz for a static
    model); ``lowpass_hz``: the analog prefilter's cut-off, one more pole."""
    mags, _ = _pole_magnitudes(model, bank)
    fastest = max(mags.max() / (2 * math.pi) if mags.size else 0.0, lowpass_hz)
    if not fastest:
        return 1000.0
    return min(_nice_up(RATE_FACTOR * fastest), MAX_SAMPLE_RATE_HZ)


def plan(model, bank, rate, duration, warm=None, lowpass_hz=0.0):
    """``(rate Hz, warm-up samples, samples, fault onset sample, notes)`` of the
    verification runs by the rules of the module docstring (``rate``,
    ``duration`` s, ``warm`` samples: the configuration's, or None; a ``warm``
    that is not a valid count is left to the ``[fdi]`` check to report);
    ``notes``: where a limit changed what was asked or derived (for the report)."""
    notes = []
    given_rate, given_duration = rate, duration
    rate = rate or default_rate(model, bank, lowpass_hz)
    if not given_rate and rate >= MAX_SAMPLE_RATE_HZ:
        notes.append(f"the derived rate is capped at the supported maximum {MAX_SAMPLE_RATE_HZ:g} Hz")
    _, stable = _pole_magnitudes(model, bank)
    filt_slow = min((-r.real for f in bank for r in np.roots(f.numeric()[1]) if r.real < 0), default=None)
    tau_f = 1 / filt_slow if filt_slow else 0.0
    grow = unstable_rate(model)
    if duration is None:
        tau = 1 / stable.min() if stable.size else 1.0
        duration = 2 * (5 * tau_f + 10 * tau)
        if grow > 0:
            cap = math.log(MAX_GROWTH) / grow
            duration = min(duration, cap)
            if duration * rate < MIN_SAMPLES and not given_rate:   # unstable: a faster rate, not a longer run
                rate = min(_nice_up(MIN_SAMPLES / duration), MAX_SAMPLE_RATE_HZ)
    if isinstance(warm, bool) or not isinstance(warm, int) or not 1 <= warm <= MAX_PERSISTENCE:
        warm = int(min(max(1, math.ceil(5 * tau_f * rate)), MAX_PERSISTENCE))
    n = int(min(max(round(duration * rate), MIN_SAMPLES if grow <= 0 else 0), MAX_SAMPLES))
    if n < 2 * warm + 4:
        raise ConfigError(f"simulation of {n} samples is too short for a warm-up of {warm} samples; "
                          "set [simulation].duration_s or [firmware].sample_rate_hz")
    if abs(n / rate - duration) > 0.5 / rate:
        notes.append(f"the {'configured' if given_duration else 'derived'} run of {duration:g} s is "
                     f"{n / rate:g} s ({MIN_SAMPLES} to {MAX_SAMPLES} samples)")
    return rate, warm, n, warm + (n - warm) // 2, notes


def _check_model(model, spec):
    where = f"model {model.name!r}"
    if len(model.filter_inputs) > MAX_RAW_INPUTS_PER_AXIS:
        raise ModelError(f"{where}: {len(model.filter_inputs)} outputs and controls; the status word's "
                         f"invalid-input mask holds {MAX_RAW_INPUTS_PER_AXIS}")
    if len(spec) > MAX_RESIDUALS_PER_BANK:
        raise ModelError(f"{where}: {len(spec)} spec rows; a bank's status word holds "
                         f"{MAX_RESIDUALS_PER_BANK} residuals")
    if model.mf > MAX_FAULTS_PER_BANK:
        raise ModelError(f"{where}: {model.mf} faults; the status word names at most {MAX_FAULTS_PER_BANK}")
    rows = [tuple(r) for r in spec]
    dup = sorted({i for i, r in enumerate(rows) if rows.index(r) != i})
    if dup:
        raise ModelError(f"{where}: spec rows {[rows.index(rows[i]) for i in dup]} and {dup} are the same; "
                         "each residual needs a row of its own")


def _check_names(cfg, model, bank):
    """``[fdi.residuals]`` and ``[fdi.input_range]`` name residuals and readings of this design."""
    for key, known in (("residuals", [f.name for f in bank]), ("input_range", model.filter_inputs)):
        unknown = sorted(set(getattr(cfg.fdi, key)) - set(known))
        if unknown:
            raise ConfigError(f"{cfg.path} [fdi.{key}]: {unknown} are not "
                              f"{'residuals' if key == 'residuals' else 'outputs or controls'} of this design; "
                              f"its {'residuals' if key == 'residuals' else 'readings'}: {list(known)}")


def _check_ranges(cfg, settings, cases, model, given):
    """The fault-free simulated readings stay within the configured validity
    ranges (else the C would inhibit them and the derivations would be
    meaningless); a faulty reading may leave its range."""
    for name in given:
        lo, hi = settings.input_range[name]
        x = cases[0][1].inputs(model, [name])[:, 0]
        if x.min() < lo or x.max() > hi:
            raise ConfigError(f"{cfg.path} [fdi.input_range].{name}: the fault-free simulated {name} spans "
                              f"{x.min():.4g} .. {x.max():.4g}, outside [{lo:g}, {hi:g}]; widen the range or "
                              "lower [simulation.amplitude] / [simulation.fault_size]")


def _check_name(name, where):
    """The C prefix ``fdi_<name>``: a C identifier, short enough for C99's 63 significant characters."""
    if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]{0,39}", name):
        raise ConfigError(f"{where}: name {name!r} must be a C identifier of at most 40 characters "
                          "(letters, digits, _; a letter first): the generated C is named fdi_<name>")


class Runs:
    """The verification runs of a model: one excitation (controls and
    disturbances by seeded multisines, noise by seeded white noise) shared by
    a fault-free run and one run per fault stepping on at sample ``onset``."""

    def __init__(self, model, rate, n, onset, sim):
        self.model, self.Ts, self.n, self.onset = model, 1.0 / rate, n, onset
        amp = [sim.amplitude.get(s.name, 1.0) for s in model.controls + model.disturbances]
        ud = excitation(n, self.Ts, model.mu + model.md, sim.seed, amp)
        self.u, self.d = ud[:, :model.mu], ud[:, model.mu:]
        rng = np.random.default_rng(sim.seed + 1)
        self.w = rng.standard_normal((n, model.mw)) * np.array([sim.noise_sigma.get(x, 0.0)
                                                                for x in model.noise_names])
        self.free = self.fault(None, 0.0)

    def fault(self, index, size):
        """The run with fault ``index`` (None: none) stepping to ``size`` at the onset."""
        f = step_fault(self.n, self.Ts, self.model.mf, index, size, self.onset * self.Ts)
        return simulate_linear(self.model, self.Ts, self.u, self.d, f, self.w)

    def cases(self, sizes):
        """``[(case name, LinearRun)]``: fault-free, then each fault at ``sizes[name]``."""
        return [("fault-free", self.free)] + [(f"{name} step", self.fault(j, sizes[name]))
                                              for j, name in enumerate(self.model.fault_names)]


def _effect_size(effect, peak):
    """Size of a fault whose unit step moves the outputs by ``|effect|`` (n, p)
    that makes its effect :data:`FAULT_EFFECT` of the fault-free ``peak`` on the
    output it moves most: by the steady effect (the median over the last
    quarter of the run), or by the peak effect for a fault with only a
    transient one."""
    ok = peak > 0
    if not ok.any():
        return 1.0
    tail = np.median(effect[-max(1, effect.shape[0] // 4):], axis=0)   # an oscillating effect too
    rel = (tail[ok] / peak[ok]).max()
    if not rel > 1e-9:
        rel = (effect.max(axis=0)[ok] / peak[ok]).max()
    return FAULT_EFFECT / float(rel) if rel > 0 else 1.0


def _held_level(x, width):
    """Largest level |x| stays at or above for ``width`` consecutive samples."""
    if x.size < width:
        return 0.0
    return float(minimum_filter1d(np.abs(x), width, mode="constant", cval=0.0).max())


def _residuals(design, model, run):
    return run_float64(design, run.inputs(model, design_raw(design))).residuals


def _float32_floor(design, model, run, warm, r64=None):
    """Per residual, twice the float32 rounding over
    :data:`~codegen.c.build.ACCURACY_LIMIT`: the least threshold for which the
    pipeline's float32-vs-float64 check holds with room on ``run`` (``r64``:
    its float64 residuals when already computed)."""
    x = run.inputs(model, design_raw(design))
    r64 = (run_float64(design, x).residuals if r64 is None else r64)[warm:]
    r32 = run_float32(design, x, status=False).residuals[warm:].astype(np.float64)
    if not r64.size:
        return np.zeros(len(design.residuals)), r64
    return 2 * np.abs(r32 - r64).max(axis=0) / ACCURACY_LIMIT, r64


def required_threshold(design, model, run, warm):
    """Per residual, the least threshold a fault-free run allows: :data:`MARGIN`
    x its float64 peak after the warm-up, and at least :func:`_float32_floor`."""
    f32, r64 = _float32_floor(design, model, run, warm)
    if not r64.size:
        return f32
    return np.maximum(MARGIN * np.abs(r64).max(axis=0), f32)


def size_test_faults(design, bank, runs, given, warm, thresholds=None):
    """``{fault: test size}``: the configured one, else the larger of the
    :data:`FAULT_EFFECT` output rule and the size at which every residual that
    must detect the fault holds at least 2.5 x its :func:`required_threshold`
    for a persistence window (so that half of it, the threshold, clears the
    requirement by 25 %), or twice its configured threshold (``thresholds``)."""
    model = runs.model
    free = _residuals(design, model, runs.free)
    floor = required_threshold(design, model, runs.free, warm)
    for i, filt in enumerate(bank):
        if filt.name in (thresholds or {}):
            floor[i] = max(floor[i], 0.8 * thresholds[filt.name])
    peak = np.abs(runs.free.y).max(axis=0)
    limits = design.axes[0].banks[0].limits
    sizes = {}
    for j, name in enumerate(model.fault_names):
        if name in given:
            sizes[name] = given[name]
            continue
        unit = runs.fault(j, 1.0)
        size = _effect_size(np.abs(unit.y - runs.free.y), peak)
        delta = _residuals(design, model, unit) - free
        for i, filt in enumerate(bank):
            held = _held_level(delta[runs.onset:, i], limits[i].persistence)
            if filt.spec[j] and held > 0:
                size = max(size, 2 * 1.25 * floor[i] / held)
        sizes[name] = float(f"{size:.2g}") if size < 1e300 else size
    return sizes


def _fdi_defaults(fdi, raw_names, residuals, warm, rate):
    """``fdi`` (:class:`~codegen.config.fdi.FDISettings`) with the derived
    values filled in where the configuration is silent (warm-up; ranges: any
    finite float32; placeholder limits for the residuals whose thresholds are
    derived later) and those residuals' names."""
    ranges = {n: fdi.input_range.get(n, (-FLOAT32_MAX, FLOAT32_MAX)) for n in raw_names} | fdi.input_range
    persistence = max(1, round(PERSISTENCE_S * rate))
    limits = {r: fdi.residuals.get(r, ResidualLimits(1.0, persistence)) for r in residuals} | fdi.residuals
    filled = dataclasses.replace(fdi, inhibit_samples=fdi.inhibit_samples or warm, input_range=ranges,
                                 residuals=limits)
    return filled, [r for r in residuals if r not in fdi.residuals]


def _fixed_defaults(settings, fixed, raw_names, cases, model, given):
    """For q31: ``(settings, fixed)`` with each raw input's range (not in
    ``given``, the configured ranges: +-2 x its simulated peak, 1-2-5) and LSB
    (not configured: a 16-bit converter over the range)."""
    ranges = dict(settings.input_range)
    lsb = dict(fixed.lsb)
    for n in raw_names:
        if n not in given:
            peak = max(float(np.abs(run.inputs(model, [n])).max()) for _, run in cases)
            hi = _nice_up(2 * peak) if peak > 0 else 1.0
            ranges[n] = (-float(hi), float(hi))
        lo, hi = ranges[n]
        lsb.setdefault(n, (hi - lo) / 2**16)
    return dataclasses.replace(settings, input_range=ranges), dataclasses.replace(fixed, lsb=lsb)


def derive_thresholds(design, bank, runs, model, names, warm, onset):
    """``{residual: threshold}`` for the residuals ``names`` by the rule of the
    module docstring, from the float64 reference of ``design`` on ``runs``
    (``[(case, LinearRun)]``, fault-free first, one ``"<fault> step"`` each)."""
    res = {name: _residuals(design, model, run) for name, run in runs}
    free = res["fault-free"]
    need = required_threshold(design, model, runs[0][1], warm)
    for name, run in runs[1:]:  # float32 rounding is larger on a run with a large test fault
        need = np.maximum(need, _float32_floor(design, model, run, warm, res[name])[0])
    limits = design.axes[0].banks[0].limits
    out = {}
    for i, filt in enumerate(bank):
        if filt.name not in names:
            continue
        least, held = float(need[i]), []
        for j, fault in enumerate(model.fault_names):
            r = res[f"{fault} step"][:, i]
            if filt.spec[j]:
                held.append((_held_level(r[onset:] - free[onset:, i], limits[i].persistence), fault))
            else:       # a decoupled fault must stay below too
                least = max(least, MARGIN * float(np.abs(r[warm:]).max()))
        level, weakest = min(held)
        threshold = 0.5 * level
        if not least < threshold < FLOAT32_MAX:
            raise ConfigError(
                f"residual {filt.name}: cannot derive a threshold: half the smallest held response to a test "
                f"fault ({threshold:.3g}, {weakest}) is not above the least the fault-free run allows "
                f"({least:.3g}: {MARGIN:g} x its fault-free peak, float32 rounding, decoupled faults); give "
                f"[fdi.residuals.{filt.name}] threshold and persistence, or [simulation.fault_size]")
        out[filt.name] = threshold
    return out


def design_raw(design):
    return [n for _, n in design.raw_inputs]


def observed_signature(design, runs, model, status_of, onset, warm):
    """``(observed rows, false alarms)``: per residual and fault, 1 if the
    residual fired (its FIRED bit) after the fault's onset; false alarms:
    samples of the fault-free run with any residual fired after the warm-up."""
    names = [r for _, _, r in design.residuals]
    obs = [[0] * model.mf for _ in names]
    false_alarms = 0
    for case, run in runs:
        fired = status_field(status_of(case)[:, 0], "fired").astype(np.int64)
        if case == "fault-free":
            false_alarms = int((fired[warm:] != 0).sum())
            continue
        j = model.fault_names.index(case[:-len(" step")])
        after = np.bitwise_or.reduce(fired[onset:]) if fired[onset:].size else 0
        for i in range(len(names)):
            obs[i][j] = int(after >> i & 1)
    return obs, false_alarms


def generate_model(model_path, spec, out, *, freqs=(0,), poles=None, config_path=None, arith="float32",
                   log=print, approximate=None):
    """Synthesise, configure, simulate, generate and verify; returns the pipeline's summary
    with ``summary.checked`` carrying the signature and the derivations. ``approximate``:
    None (exact synthesis) or the options of :func:`codegen.fdi.approximate.afd_synthesize`."""
    check_writable(out)
    model = load_model_file(model_path)
    _check_model(model, spec)
    bank = (synthesize(model, spec, poles, freqs=freqs) if approximate is None
            else afd_synthesize(model, spec, freqs=freqs, **approximate))
    cfg = load_model_config(config_path, model)
    _check_name(cfg.name, f"{cfg.path} [meta]" if cfg.name != model.name else f"{model_path} [model]")
    _check_names(cfg, model, bank)
    rate, warm, n, onset, notes = plan(model, bank, cfg.sample_rate_hz, cfg.simulation.duration_s,
                                       cfg.fdi.inhibit_samples, cfg.preprocessing.analog_lowpass_hz)
    below_nyquist(cfg.preprocessing.analog_lowpass_hz, rate, f"{cfg.path} [preprocessing].analog_lowpass_hz")
    derived_rate = cfg.sample_rate_hz is None
    check_rate(cfg.fdi, rate, f"{cfg.path} [fdi]")
    raw_names = list(model.filter_inputs)
    given_ranges = dict(cfg.fdi.input_range)
    settings, derived = _fdi_defaults(cfg.fdi, raw_names, [f.name for f in bank], warm, rate)
    cfg = dataclasses.replace(cfg, sample_rate_hz=rate, fdi=settings)
    banks = {model.name: {BANK: bank}}
    design0 = design_firmware(cfg, banks, settings, raw_names)
    runs = Runs(model, rate, n, onset, cfg.simulation)
    given_thr = {r: lim.threshold for r, lim in settings.residuals.items() if r not in derived}
    settle = settings.settle_samples    # inhibit + start-up trim windows: the residuals are evaluated after
    if settle >= onset:
        raise ConfigError(f"{cfg.path} [fdi]: the inhibit and start-up trim windows ({settle} samples) reach the "
                          f"test faults' onset (sample {onset}); shorten the trims or lengthen the simulation")
    sizes = size_test_faults(design0, bank, runs, cfg.simulation.fault_size, settle, given_thr)
    cases = runs.cases(sizes)
    _check_ranges(cfg, settings, cases, model, given_ranges)
    rule = "from the configuration"
    if derived:
        thresholds = derive_thresholds(design0, bank, cases, model, derived, settle, onset)
        limits = dict(settings.residuals)
        limits.update({r: ResidualLimits(float(np.float32(t)), limits[r].persistence) for r, t in thresholds.items()})
        settings = dataclasses.replace(settings, residuals=limits)
        cfg = dataclasses.replace(cfg, fdi=settings)
        rule = (f"derived for {', '.join(derived)}: half the smallest level a detected test fault holds for the "
                "persistence window, above the least threshold the fault-free run allows (docs/generate.md)")
    if arith == "q31":
        settings, fixed = _fixed_defaults(settings, cfg.fixedpoint, raw_names, cases, model, given_ranges)
        cfg = dataclasses.replace(cfg, fdi=settings, fixedpoint=fixed)
    spec_rows = [list(map(int, f.spec)) for f in bank]

    def check(summary, inputs):
        statuses = {c.name: c.run.status for c in summary.cases}     # the backend's reference runs
        obs, fa = observed_signature(summary.design, cases, model, statuses.__getitem__, onset, settle)
        if fa:
            raise FirmwareError(f"the fault-free simulation of {model.name} raises {fa} samples of alarms "
                                "after the warm-up; raise the thresholds")
        if obs != spec_rows:
            raise FirmwareError(f"observed fault signature {obs} differs from the spec {spec_rows} "
                                f"(faults {model.fault_names}); check the thresholds and [simulation.fault_size]")
        return {"model_check": {
            "faults": model.fault_names, "residuals": [f.name for f in bank],
            "rows": [{"name": f.name, "spec": s, "observed": o} for f, s, o in zip(bank, spec_rows, obs)],
            "rule": rule, "samples": n, "rate": f"{rate:g}", "onset": f"{onset / rate:g}",
            "warm": settings.inhibit_samples, "seed": cfg.simulation.seed, "sizes": sizes,
            "amplitudes": {s.name: cfg.simulation.amplitude.get(s.name, 1.0)
                           for s in model.controls + model.disturbances},
            "default_amplitude": any(s.name not in cfg.simulation.amplitude
                                     for s in model.controls + model.disturbances),
            "noise": dict(cfg.simulation.noise_sigma), "notes": notes,
            "derived_rate": derived_rate}}

    return pipeline.generate(cfg, banks, out, cases=lambda design: [(c, r.inputs(model, raw_names)) for c, r in cases],
                             arith=arith, settings=settings, raw_inputs=raw_names, tool=TOOL,
                             check=check, log=log)
