"""``tvcfdi generate``: a user's model -> verified C, by the same pipeline as
the Fly Safe firmware (:func:`tvcfdi.pipeline.generate`).

    tvcfdi generate --model MODEL.toml --spec ROWS [--weak | --freqs F,...]
                    [--poles P] [--config FDI.toml] [--rate HZ] [--arith float32|q31] --out DIR

1. load the model (docs/model-format.md), synthesise one bank with a
   residual per spec row (:func:`codegen.fdi.synthesis.synthesize`);
2. the FDI configuration (docs/generate.md); what it leaves out is derived
   by the rules below, and the report says which;
3. simulate the model itself (:mod:`codegen.fdi.simulation`): controls and
   disturbances excited by seeded multisines, one run fault-free and one per
   fault with that fault stepping on half-way, the simulation's own loop
   closed on the modes that would run away;
4. the pipeline: design, render, build, C bit-exact against the float32
   Python reference on those runs; then the observed fault signature (which
   residuals fire after each fault's onset) must equal the spec, the
   fault-free run must raise no alarm, and a permanent test fault seen at DC
   must stay isolated once isolated.

The C contract: inputs are the model's outputs, then its controls, in file
order, SI, float32 (``FDI_<NAME>_N_INPUTS_TOTAL`` per step), each read as
given (an output's ``source``/``source_tf`` document where it comes from; the
C does not recompute it). One axis, named after the model, and one bank
(:data:`BANK`): one status word (``FDI_<NAME>_N_STATUS_TOTAL``).

Derivation rules (each used only when the configuration is silent; the
table in docs/generate.md):

* sample rate: ``--rate``, else the configured one, else the 1-2-5 rate at
  least :data:`RATE_FACTOR` x the fastest pole frequency of the model and of
  the residual filters (|p| / 2 pi);
* warm-up (``inhibit_samples``): 5 slowest filter time constants;
* simulation: 2 x (5 filter + 10 model time constants of the slowest stable
  poles of the simulation's closed loop), :data:`MIN_SAMPLES` to
  :data:`MAX_SAMPLES` samples; with an unstable mode no control reaches,
  short enough that it grows at most :data:`MAX_GROWTH`-fold, at a rate
  raised to keep :data:`MIN_SAMPLES`; multisine peaks from the ranges or the
  gains (:func:`codegen.fdi.simulation.excitation_peaks`);
* test fault size: its largest effect on an output :data:`FAULT_EFFECT` of that
  output's fault-free peak, raised until every residual that must detect it
  holds 2.5 x its least threshold (:func:`size_test_faults`), shrunk where its
  run blocks another fault's threshold (:func:`_derive_with_sizes`);
* least threshold: the largest of :data:`MARGIN` x the fault-free float64
  peak after the warm-up, 2 x the float32 rounding / 1 % on every run, and
  :data:`MARGIN` x the leakage of the faults it decouples; the report names
  which (:func:`least_thresholds`);
* threshold: half the smallest level a detected test fault gives the
  residual (the fault part: faulty run minus fault-free run): for a fault it
  sees at DC the least level over the last half of the run (what a permanent
  fault keeps), else the largest it holds for a persistence window; an
  error naming the residual, the term that blocks it and the value to give
  if that is not above the least threshold;
* persistence: 5 ms (at least one sample);
* the Teensy sketch (float32, ``sketch/<name>/``, docs/sketch.md): a weak
  hook per reading (NaN until defined), the frame node on the frame layout
  of configs/fly_safe.toml ``[frames]`` with this model's signals;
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
from tvcfdi.backends import check_poles, check_rounding
from codegen.c.build_rules import ACCURACY_LIMIT
from codegen.c.build import FirmwareError
from codegen.c.output import check_writable
from codegen.c.sketch import frames_for, sketch_app
from codegen.config import FLOAT32_MAX, MAX_SAMPLE_RATE_HZ, ConfigError, load_config, load_model_config
from codegen.config.fdi import MAX_PERSISTENCE, ResidualLimits, check_rate
from codegen.config.values import below_nyquist, sample_rate
from codegen.discrete.design import design_firmware
from codegen.discrete.evaluation import (HEALTHY, ISOLATED, MAX_FAULTS_PER_BANK, MAX_RAW_INPUTS_PER_AXIS, MAX_RESIDUALS_PER_BANK,
                                         status_field)
from codegen.fdi.errors import ModelError
from codegen.fdi.model_file import load_model_file
from codegen.fdi.simulation import (excitation, excitation_peaks, numeric_state_space, range_peak,
                                    sampled_plant, step_fault)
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
    """|p| (rad/s) of the model's and the filters' nonzero poles."""
    A = numeric_state_space(model)[0]
    plant = np.linalg.eigvals(A) if A.size else np.array([])
    filt = np.concatenate([np.roots(f.numeric()[1]) for f in bank] or [np.array([])])
    mags = np.abs(np.concatenate([plant, filt]))
    return mags[mags > 1e-12]


def default_rate(model, bank, lowpass_hz=0.0):
    """Sample rate (Hz) by the rule of the module docstring (1 kHz for a static
    model); ``lowpass_hz``: the analog prefilter's cut-off, one more pole."""
    mags = _pole_magnitudes(model, bank)
    fastest = max(mags.max() / (2 * math.pi) if mags.size else 0.0, lowpass_hz)
    if not fastest:
        return 1000.0
    return min(_nice_up(RATE_FACTOR * fastest), MAX_SAMPLE_RATE_HZ)


def plan(model, bank, rate, duration, warm=None, lowpass_hz=0.0, closed_loop=True):
    """``(rate Hz, warm-up samples, samples, fault onset sample, notes, plant)``
    of the verification runs by the rules of the module docstring (``rate``,
    ``duration`` s, ``warm`` samples: the configuration's, or None; a ``warm``
    that is not a valid count is left to the ``[fdi]`` check to report);
    ``notes``: where a limit changed what was asked or derived (for the
    report); ``plant``: the sampled model with the simulation's loop
    (:func:`codegen.fdi.simulation.sampled_plant`), whose poles set the run length."""
    notes = []
    given_rate, given_duration = rate, duration
    rate = rate or default_rate(model, bank, lowpass_hz)
    if not given_rate and rate >= MAX_SAMPLE_RATE_HZ:
        notes.append(f"the derived rate is capped at the supported maximum {MAX_SAMPLE_RATE_HZ:g} Hz")
    plant = sampled_plant(model, 1.0 / rate, closed_loop)
    filt_slow = min((-r.real for f in bank for r in np.roots(f.numeric()[1]) if r.real < 0), default=None)
    tau_f = 1 / filt_slow if filt_slow else 0.0
    grow = plant.growth
    if duration is None:
        stable = -plant.poles.real[plant.poles.real < -1e-12]
        tau = 1 / stable.min() if stable.size else 1.0
        duration = 2 * (5 * tau_f + 10 * tau)
        if grow > 0:
            cap = math.log(MAX_GROWTH) / grow
            duration = min(duration, cap)
            if duration * rate < MIN_SAMPLES and not given_rate:   # unstable: a faster rate, not a longer run
                rate = min(_nice_up(MIN_SAMPLES / duration), MAX_SAMPLE_RATE_HZ)
                plant = sampled_plant(model, 1.0 / rate, closed_loop)
    if isinstance(warm, bool) or not isinstance(warm, int) or not 1 <= warm <= MAX_PERSISTENCE:
        warm = int(min(max(1, math.ceil(5 * tau_f * rate)), MAX_PERSISTENCE))
    n = int(min(max(round(duration * rate), MIN_SAMPLES if grow <= 0 else 0), MAX_SAMPLES))
    if n < 2 * warm + 4:
        raise ConfigError(f"simulation of {n} samples is too short for a warm-up of {warm} samples; "
                          "set [simulation].duration_s or [firmware].sample_rate_hz (--rate)")
    if abs(n / rate - duration) > 0.5 / rate:
        notes.append(f"the {'configured' if given_duration else 'derived'} run of {duration:g} s is "
                     f"{n / rate:g} s ({MIN_SAMPLES} to {MAX_SAMPLES} samples)")
    return rate, warm, n, warm + (n - warm) // 2, notes, plant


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
    disturbances by seeded multisines, sized by
    :func:`~codegen.fdi.simulation.excitation_peaks`; noise inputs and sensor
    noise by seeded white noise) shared by a fault-free run and one run per
    fault stepping on at sample ``onset``, on ``plant`` (its loop closed where
    it moves a mode). Derived peaks are scaled down together when the
    fault-free run would take an output or a control beyond its
    ``range`` share (:func:`~codegen.fdi.simulation.range_peak`)."""

    def __init__(self, plant, n, onset, sim):
        model = self.model = plant.model
        self.plant, self.Ts, self.n, self.onset = plant, plant.Ts, n, onset
        names = [s.name for s in model.controls + model.disturbances]
        self.peaks = excitation_peaks(plant, sim.amplitude)
        unit = excitation(n, self.Ts, len(names), sim.seed, 1.0)
        rng = np.random.default_rng(sim.seed + 1)
        sigma = lambda names: np.array([sim.noise_sigma.get(x, 0.0) for x in names])
        self.w = rng.standard_normal((n, model.mw)) * sigma(model.noise_names)
        self.v = rng.standard_normal((n, model.p)) * sigma([s.name for s in model.outputs])
        self.scaled = None
        self._excite(unit)
        over = self._range_ratio()
        derived = [k for k in names if self.peaks[k][1] != "configured"]
        if over is not None and over[0] > 1 and derived:
            self.scaled = over
            self.peaks.update({k: (self.peaks[k][0] / over[0], self.peaks[k][1]) for k in derived})
            self._excite(unit)

    def _excite(self, unit):
        model = self.model
        amp = np.array([self.peaks[s.name][0] for s in model.controls + model.disturbances])
        ud = unit * amp
        self.e, self.d = ud[:, :model.mu], ud[:, model.mu:]
        self.free = self.fault(None, 0.0)

    def _range_ratio(self):
        """``(ratio, signal)``: the largest fault-free peak of an output or control
        over its range share, or None when no output or control has a range."""
        model = self.model
        worst = None
        for s in model.outputs + model.controls:
            if s.range:
                ratio = float(np.abs(self.free.inputs(model, [s.name])).max()) / range_peak(s)
                worst = max(worst or (ratio, s.name), (ratio, s.name))
        return worst

    def fault(self, index, size):
        """The run with fault ``index`` (None: none) stepping to ``size`` at the onset."""
        f = step_fault(self.n, self.Ts, self.model.mf, index, size, self.onset * self.Ts)
        return self.plant.run(self.e, self.d, f, self.w, self.v)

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


#: a residual "keeps" a fault when its DC response is at least this share of
#: its step response's peak: it is then judged, and thresholded, by that level
STEADY_SHARE = 0.1


def steady_pairs(bank, model):
    """``{(residual index, fault index)}`` where the residual keeps the fault: its
    DC response ``|Rf_ij(0)|`` is at least :data:`STEADY_SHARE` of the peak of
    its step response (a permanent fault holds it away from 0). A fault seen
    only transiently (``Rf_ij(0) = 0``, or a small DC gain under a large
    transient: the Fly Safe stroke fault in r_f2_MA_f3_MA, 3.8e-5 under 6.7)
    is not."""
    from scipy.signal import step

    out = set()
    for i, f in enumerate(bank):
        num, den = f.numeric(internal=True)
        slow = min(-np.roots(den).real, default=1.0) if den.size > 1 else 1.0
        for j in range(model.mf):
            dc = num[j][-1] / den[-1]
            if not f.spec[j] or not abs(dc) > 0:
                continue
            peak = abs(dc) if den.size == 1 else float(np.abs(step((num[j], den), T=np.linspace(0, 12 / slow, 4000))[1]).max())
            if abs(dc) >= STEADY_SHARE * peak:
                out.add((i, j))
    return out


def _fault_level(x, width, steady):
    """The level a residual's fault part ``x`` (after the onset) shows its
    threshold: for a fault it keeps (``steady``), the least ``|x|`` over the
    last half of the run, the level a permanent fault keeps (a transient above
    it must not set a threshold the fault then falls below: "isolated,
    healthy"); else the largest level it holds for ``width`` samples."""
    if steady:
        return float(np.abs(x[x.size // 2:]).min()) if x.size else 0.0
    return _held_level(x, width)


def _held_level(x, width):
    """Largest level |x| stays at or above for ``width`` consecutive samples."""
    if x.size < width:
        return 0.0
    return float(minimum_filter1d(np.abs(x), width, mode="constant", cval=0.0).max())


def _residuals(design, model, run):
    return run_float64(design, run.inputs(model, design_raw(design))).residuals


def _float32_rounding(design, model, run, warm, r64=None):
    """Per residual, the largest float32 rounding ``|r32 - r64|`` after the
    warm-up on ``run`` (``r64``: its float64 residuals when already computed)."""
    x = run.inputs(model, design_raw(design))
    r64 = (run_float64(design, x).residuals if r64 is None else r64)[warm:]
    r32 = run_float32(design, x, status=False).residuals[warm:].astype(np.float64)
    return np.abs(r32 - r64).max(axis=0) if r64.size else np.zeros(len(design.residuals))


@dataclasses.dataclass(frozen=True)
class Least:
    """The least threshold a residual's runs allow, and the term that sets it:
    ``term`` ``"fault-free peak"`` (:data:`MARGIN` x the fault-free float64
    peak: discretisation, sensor noise), ``"float32 rounding"`` (2 x the
    rounding over :data:`~codegen.c.build.ACCURACY_LIMIT`, so that the
    pipeline's float32-vs-float64 check holds with room) or ``"leakage"``
    (:data:`MARGIN` x the peak on the run of a fault it decouples); ``case``:
    the run it was measured on; ``detail``: the measurement, in words."""

    value: float
    term: str
    case: str
    detail: str


def _peak_reading(model, run, names):
    """``(name, peak)`` of the reading with the largest magnitude on ``run``."""
    peaks = np.abs(run.inputs(model, names)).max(axis=0)
    k = int(np.argmax(peaks))
    return names[k], float(peaks[k])


def least_thresholds(design, bank, cases, model, warm, res=None):
    """Per residual, its :class:`Least` over ``cases`` (``[(case, LinearRun)]``,
    fault-free first; ``res``: their float64 residuals by case, when computed)."""
    res = res or {name: _residuals(design, model, run) for name, run in cases}
    names = design_raw(design)
    terms = [[] for _ in bank]
    free = res["fault-free"][warm:]
    for i in range(len(bank)):
        peak = float(np.abs(free[:, i]).max()) if free.size else 0.0
        terms[i].append(Least(MARGIN * peak, "fault-free peak", "fault-free",
                              f"{MARGIN:g} x the fault-free peak {peak:.3g}"))
    for case, run in cases:
        err = _float32_rounding(design, model, run, warm, res[case])
        sig, level = _peak_reading(model, run, names)
        for i in range(len(bank)):
            terms[i].append(Least(2 * float(err[i]) / ACCURACY_LIMIT, "float32 rounding", case,
                                  f"2 x the float32 rounding {err[i]:.3g} / {100 * ACCURACY_LIMIT:g} % on the "
                                  f"{case} run (largest reading {sig}, {level:.4g} in magnitude)"))
    for j, fault in enumerate(model.fault_names):
        r = res.get(f"{fault} step", np.zeros((0, len(bank))))[warm:]
        for i, filt in enumerate(bank):
            if not filt.spec[j] and r.size:
                peak = float(np.abs(r[:, i]).max())
                terms[i].append(Least(MARGIN * peak, "leakage", f"{fault} step",
                                      f"{MARGIN:g} x the peak {peak:.3g} on the run of {fault}, which it decouples"))
    return [max(ts, key=lambda x: x.value) for ts in terms]


def size_test_faults(design, bank, runs, given, warm, thresholds=None, only=None, effect=True):
    """``{fault: test size}``: the configured one, else the larger of the
    :data:`FAULT_EFFECT` output rule and the size at which every residual that
    must detect the fault holds at least 2.5 x its least threshold on the
    fault-free run (:func:`least_thresholds`)
    for a persistence window (so that half of it, the threshold, clears the
    requirement by 25 %), or twice its configured threshold (``thresholds``);
    ``only``: that fault alone; ``effect`` False: without the output rule
    (the least size its residuals need)."""
    model = runs.model
    free = _residuals(design, model, runs.free)
    floor = np.array([x.value for x in least_thresholds(design, bank, [("fault-free", runs.free)], model, warm,
                                                        {"fault-free": free})])
    for i, filt in enumerate(bank):
        if filt.name in (thresholds or {}):
            floor[i] = max(floor[i], 0.8 * thresholds[filt.name])
    peak = np.abs(runs.free.y).max(axis=0)
    limits = design.axes[0].banks[0].limits
    steady = steady_pairs(bank, model)
    sizes = {}
    for j, name in enumerate(model.fault_names):
        if only is not None and name != only:
            continue
        if name in given:
            sizes[name] = given[name]
            continue
        unit = runs.fault(j, 1.0)
        size = _effect_size(np.abs(unit.y - runs.free.y), peak) if effect else 0.0
        delta = _residuals(design, model, unit) - free
        for i, filt in enumerate(bank):
            held = _fault_level(delta[runs.onset:, i], limits[i].persistence, (i, j) in steady)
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


def derive_thresholds(design, bank, runs, model, names, warm, onset, sizes, cache=None):
    """``({residual: threshold}, [Least per residual])`` for the residuals
    ``names`` by the rule of the module docstring, from the float64 reference
    of ``design`` on ``runs`` (``[(case, LinearRun)]``, fault-free first, one
    ``"<fault> step"`` each, at test fault ``sizes``); a :class:`ConfigError`
    naming the term that blocks it and the value to give when one cannot be
    derived. ``cache``: ``(residuals by case, least)`` of an earlier call on
    the same runs and filters (they do not depend on the thresholds or the
    persistence)."""
    if cache is None:
        res = {name: _residuals(design, model, run) for name, run in runs}
        cache = res, least_thresholds(design, bank, runs, model, warm, res)
    res, least = cache
    free = res["fault-free"]
    limits = design.axes[0].banks[0].limits
    steady = steady_pairs(bank, model)
    out = {}
    for i, filt in enumerate(bank):
        if filt.name not in names:
            continue
        held = [(_fault_level(res[f"{fault} step"][onset:, i] - free[onset:, i], limits[i].persistence,
                              (i, j) in steady), fault)
                for j, fault in enumerate(model.fault_names) if filt.spec[j]]
        level, weakest = min(held)
        threshold = 0.5 * level
        if not least[i].value < threshold < FLOAT32_MAX:
            raise ThresholdError(filt.name, threshold, weakest, least[i], sizes)
        out[filt.name] = threshold
    return out, least, cache


class ThresholdError(ConfigError):
    """No threshold of ``residual`` lies above its :class:`Least` ``least`` and
    below half the held response ``threshold x 2`` to its weakest test fault
    ``weakest``; the message names the term and the value to give."""

    def __init__(self, residual, threshold, weakest, least, sizes):
        self.residual, self.threshold, self.weakest, self.least = residual, threshold, weakest, least
        super().__init__(f"residual {residual}: cannot derive a threshold: half the smallest held response to a "
                         f"test fault ({threshold:.3g}, {weakest}) is not above the least the runs allow "
                         f"({least.value:.3g}), set by {least.term}: {least.detail}; "
                         + _remedy(residual, least, threshold, weakest, sizes))

    @property
    def other_fault(self):
        """The test fault whose run sets the least threshold, when it is not the weakest one."""
        case = self.least.case
        fault = case[:-len(" step")] if case.endswith(" step") else None
        return fault if fault != self.weakest else None


def _with_thresholds(settings, thresholds):
    """``settings`` with the ``thresholds`` ({residual: value}, as float32) in its limits."""
    limits = dict(settings.residuals)
    limits.update({r: dataclasses.replace(limits[r], threshold=float(np.float32(t))) for r, t in thresholds.items()})
    return dataclasses.replace(settings, residuals=limits)


#: rounds of :func:`_hold_isolation`, each doubling a chattering column's persistence
HOLD_ROUNDS = 4


def _hold_isolation(cfg, model, bank, settings, raw_names, cases, derived, steady, derivation):
    """``(settings, {residual: persistence})``: the derived residuals' persistence
    doubled, for at most :data:`HOLD_ROUNDS` rounds, where the float32
    reference isolates a permanent test fault and releases it again (sensor
    noise chattering about a threshold the fault part crosses slowly), the
    thresholds derived again at the new persistence; ``derivation``: ``(warm,
    onset, sizes, cache)`` of :func:`derive_thresholds`."""
    warm, onset, sizes, cache = derivation
    by_case = dict(cases)
    banks = {model.name: {BANK: bank}}
    raised = {}
    for _ in range(HOLD_ROUNDS):
        design = design_firmware(dataclasses.replace(cfg, fdi=settings), banks, settings, raw_names)
        released = [j for j, fault in enumerate(model.fault_names) if fault in steady and released_isolation(
            run_float32(design, by_case[f"{fault} step"].inputs(model, raw_names)).status[:, 0], onset,
            design.sample_time)]
        chatter = [f.name for f in bank if f.name in derived and any(f.spec[j] for j in released)
                   and settings.residuals[f.name].persistence < MAX_PERSISTENCE]
        if not chatter:
            break
        limits = dict(settings.residuals)
        for name in chatter:
            limits[name] = dataclasses.replace(limits[name], persistence=min(2 * limits[name].persistence,
                                                                             MAX_PERSISTENCE))
            raised[name] = limits[name].persistence
        settings = dataclasses.replace(settings, residuals=limits)
        design = design_firmware(dataclasses.replace(cfg, fdi=settings), banks, settings, raw_names)
        thresholds = derive_thresholds(design, bank, cases, model, derived, warm, onset, sizes, cache)[0]
        settings = _with_thresholds(settings, thresholds)
    return settings, raised


#: rounds of :func:`_derive_with_sizes`
RESIZE_ROUNDS = 6


def _derive_with_sizes(design, bank, runs, model, names, warm, sizes, cases, given, thresholds):
    """:func:`derive_thresholds`, resizing the derived test faults
    (:func:`_resized`) where they block it, for at most :data:`RESIZE_ROUNDS`
    rounds; returns ``(thresholds, least, sizes, cases, cache)``."""
    for _ in range(RESIZE_ROUNDS):
        try:
            out, least, cache = derive_thresholds(design, bank, cases, model, names, warm, runs.onset, sizes)
            return out, least, sizes, cases, cache
        except ThresholdError as exc:
            sizes = _resized(exc, design, bank, runs, warm, sizes, given, thresholds)
            if sizes is None:
                raise
            cases = runs.cases(sizes)
    out, least, cache = derive_thresholds(design, bank, cases, model, names, warm, runs.onset, sizes)
    return out, least, sizes, cases, cache


def _resized(exc, design, bank, runs, warm, sizes, given, thresholds):
    """New test fault sizes for a :class:`ThresholdError`, or None: a derived
    fault whose own run sets the least threshold (float32 rounding of a large
    residual, leakage) is shrunk toward what its own residuals need
    (:func:`size_test_faults`); failing that, a derived weakest fault not
    blocked by its own run is grown by the shortfall (x 1.25)."""
    fault, weakest = exc.other_fault, exc.weakest
    if fault is not None and fault not in given:
        need = size_test_faults(design, bank, runs, {}, warm, thresholds, only=fault, effect=False)[fault]
        smaller = max(need, float(f"{0.8 * sizes[fault] * exc.threshold / exc.least.value:.2g}"))
        if smaller < sizes[fault]:
            return dict(sizes, **{fault: smaller})
    if weakest not in given and exc.least.case != f"{weakest} step" and exc.threshold > 0:
        return dict(sizes, **{weakest: float(f"{1.25 * sizes[weakest] * exc.least.value / exc.threshold:.2g}")})
    return None


def _remedy(residual, least, threshold, weakest, sizes):
    """The one value to give for a residual whose derived threshold is blocked by ``least``."""
    case_fault = least.case[:-len(" step")] if least.case.endswith(" step") else None
    given = f"or give [fdi.residuals.{residual}] threshold and persistence from logged fault-free data"
    ratio = least.value / threshold if threshold > 0 else math.inf
    if case_fault is not None and case_fault != weakest:     # a large test fault of another run sets it
        return (f"give [simulation.fault_size].{case_fault} below {sizes[case_fault] / ratio:.2g} "
                f"(it is {sizes[case_fault]:.3g}), {given}")
    if least.term == "float32 rounding":
        return ("float32 cannot resolve the residual on that run: a filter pole or zero close to z = 1 (a stiff "
                "plant: give --rate lower, or --poles) or readings that grow large (a position that runs away: "
                "keep [simulation].closed_loop = true, give the position as a wrapped or differenced count); "
                + given)
    return (f"give [simulation.fault_size].{weakest} above {1.25 * sizes[weakest] * ratio:.2g} "
            f"(it is {sizes[weakest]:.3g}), {given}")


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


def _poles_text(moved):
    """``"[-0 -1.2] -> [-15.7 -14.5]"``: the poles (rad/s) the simulation's loop moved, and where."""
    show = lambda ps: "[" + ", ".join(f"{p.real:.3g}" + (f"{p.imag:+.3g}j" if abs(p.imag) > 1e-9 else "")
                                       for p in ps) + "]"
    return f"{show(moved[0])} -> {show(moved[1])}"


def _steady_faults(bank, model):
    """Faults every residual of whose column keeps (:func:`steady_pairs`):
    a permanent one must stay isolated once it is."""
    pairs = steady_pairs(bank, model)
    return [fault for j, fault in enumerate(model.fault_names)
            if any(f.spec[j] for f in bank) and all((i, j) in pairs for i, f in enumerate(bank) if f.spec[j])]


def released_isolation(status, onset, Ts):
    """``(isolated at s, released at s)`` when the bank, once it isolates a
    fault after ``onset``, goes back to healthy, or ends the run in another
    state than isolating that fault (the one it names at the end, or the first
    it named); else None. Patterns on the way to the verdict (one residual of
    a column firing before another: "detected", another fault for a few
    samples) are not releases; ``[fdi] isolation_hold_samples`` hides them."""
    state = status_field(status, "state")[onset:]
    fault = status_field(status, "fault")[onset:]
    iso = state == ISOLATED
    if not iso.any():
        return None
    final = fault[-1] if iso[-1] else fault[np.flatnonzero(iso)[0]]
    hit = np.flatnonzero(iso & (fault == final))
    if not hit.size:
        return None
    k = hit[0]
    bad = np.flatnonzero(state[k:] == HEALTHY)
    if bad.size:
        return (onset + k) * Ts, (onset + k + bad[0]) * Ts
    if not (iso[-1] and fault[-1] == final):
        return (onset + k) * Ts, (onset + state.size - 1) * Ts
    return None


def generate_model(model_path, spec, out, *, freqs=(0,), poles=None, config_path=None, arith="float32",
                   log=print, approximate=None, rate=None):
    """Synthesise, configure, simulate, generate and verify; returns the pipeline's summary
    with ``summary.checked`` carrying the signature and the derivations. ``approximate``:
    None (exact synthesis) or the options of :func:`codegen.fdi.approximate.afd_synthesize`;
    ``rate``: the sample rate (Hz, ``--rate``), over ``[firmware].sample_rate_hz``."""
    check_writable(out)
    p = prepare_model(model_path, spec, freqs=freqs, poles=poles, config_path=config_path, arith=arith,
                      approximate=approximate, rate=rate)
    return pipeline.generate(p.config, p.banks, out, cases=p.cases, arith=arith, settings=p.settings,
                             raw_inputs=p.raw_inputs, tool=TOOL, check=p.check, log=log,
                             app_files=sketch_app(_frames) if arith == "float32" else None)


@dataclasses.dataclass(frozen=True)
class PreparedModel:
    """What :func:`generate_model` hands the pipeline: the configuration with
    every derived value, the bank, the settings and raw-input order, the
    verification cases and the signature check."""

    config: object
    banks: dict
    settings: object
    raw_inputs: list
    cases: object
    check: object

    def design(self):
        """The discrete design the pipeline generates (its digest is design.json's)."""
        return design_firmware(self.config, self.banks, self.settings, self.raw_inputs)


def prepare_model(model_path, spec, *, freqs=(0,), poles=None, config_path=None, arith="float32",
                  approximate=None, rate=None):
    """Synthesise, configure and simulate a model as :func:`generate_model` does,
    up to the pipeline (nothing is written): a :class:`PreparedModel`."""
    model = load_model_file(model_path)
    _check_model(model, spec)
    bank = (synthesize(model, spec, poles, freqs=freqs) if approximate is None
            else afd_synthesize(model, spec, freqs=freqs, **approximate))
    cfg = load_model_config(config_path, model)
    rate_source = ("--rate" if rate is not None else
                   "[firmware].sample_rate_hz" if cfg.sample_rate_hz is not None else None)
    if rate is not None:
        cfg = dataclasses.replace(cfg, sample_rate_hz=sample_rate(rate, "--rate"))
    _check_name(cfg.name, f"{cfg.path} [meta]" if cfg.name != model.name else f"{model_path} [model]")
    _check_names(cfg, model, bank)
    sim = cfg.simulation
    derived_rate = cfg.sample_rate_hz is None
    raw_names = list(model.filter_inputs)
    given_ranges = dict(cfg.fdi.input_range)

    def configure(bank):
        rate, warm, n, onset, notes, plant = plan(model, bank, cfg.sample_rate_hz, sim.duration_s,
                                                  cfg.fdi.inhibit_samples, cfg.preprocessing.analog_lowpass_hz,
                                                  sim.closed_loop)
        below_nyquist(cfg.preprocessing.analog_lowpass_hz, rate, f"{cfg.path} [preprocessing].analog_lowpass_hz")
        check_rate(cfg.fdi, rate, f"{cfg.path} [fdi]")
        settings, derived = _fdi_defaults(cfg.fdi, raw_names, [f.name for f in bank], warm, rate)
        design = design_firmware(dataclasses.replace(cfg, sample_rate_hz=rate, fdi=settings),
                                 {model.name: {BANK: bank}}, settings, raw_names)
        return rate, warm, n, onset, notes, plant, settings, derived, design

    rate, warm, n, onset, notes, plant, settings, derived, design0 = configure(bank)
    check_poles(design0)            # filters float32 cannot carry: refused before the runs
    check_rounding(design0, n)
    cfg = dataclasses.replace(cfg, sample_rate_hz=rate, fdi=settings)
    banks = {model.name: {BANK: bank}}
    runs = Runs(plant, n, onset, sim)
    given_thr = {r: lim.threshold for r, lim in settings.residuals.items() if r not in derived}
    settle = settings.settle_samples    # inhibit + start-up trim windows: the residuals are evaluated after
    if settle >= onset:
        raise ConfigError(f"{cfg.path} [fdi]: the inhibit and start-up trim windows ({settle} samples) reach the "
                          f"test faults' onset (sample {onset}); shorten the trims or lengthen the simulation")
    sizes = size_test_faults(design0, bank, runs, sim.fault_size, settle, given_thr)
    cases = runs.cases(sizes)
    _check_ranges(cfg, settings, cases, model, given_ranges)
    rule = "from the configuration"
    least = None
    steady = _steady_faults(bank, model)
    if derived:
        thresholds, least, sizes, cases, cache = _derive_with_sizes(design0, bank, runs, model, derived, settle,
                                                                     sizes, cases, set(sim.fault_size), given_thr)
        settings = _with_thresholds(settings, thresholds)
        settings, raised = _hold_isolation(cfg, model, bank, settings, raw_names, cases, derived, steady,
                                           (settle, onset, sizes, cache))
        notes += [f"{r}: persistence raised to {p} samples so that a permanent test fault stays isolated "
                  "(the residual chattered about its threshold)" for r, p in raised.items()]
        cfg = dataclasses.replace(cfg, fdi=settings)
        rule = (f"derived for {', '.join(derived)}: half the smallest level a detected test fault gives the residual "
                "(the level a permanent fault keeps, or for a fault seen only transiently the level it holds for "
                "the persistence window), above the least threshold the runs allow (docs/generate.md)")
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
        for fault in steady:
            flicker = released_isolation(statuses[f"{fault} step"][:, 0], onset, 1.0 / rate)
            if flicker:
                raise FirmwareError(f"the permanent test fault {fault} is isolated at {flicker[0]:g} s and released "
                                    f"at {flicker[1]:g} s: a residual of its column falls below its threshold "
                                    "after firing (an inverse response or an oscillating one); give "
                                    "[fdi.residuals] thresholds below the level the fault keeps, or --poles")
        readings = {name: float(max(np.abs(r.inputs(model, [name])).max() for _, r in cases)) for name in raw_names}
        return {"model_check": {
            "faults": model.fault_names, "residuals": [f.name for f in bank],
            "rows": [{"name": f.name, "spec": s, "observed": o} for f, s, o in zip(bank, spec_rows, obs)],
            "rule": rule, "samples": n, "rate": f"{rate:g}", "onset": f"{onset / rate:g}",
            "warm": settings.inhibit_samples, "seed": sim.seed, "sizes": sizes,
            "amplitudes": {k: v for k, (v, _) in runs.peaks.items()},
            "amplitude_rules": {k: why for k, (_, why) in runs.peaks.items()},
            "scaled": runs.scaled, "readings": readings, "steady": steady,
            "loop": _poles_text(plant.moved()) if plant.closed else None,
            "least": [{"name": f.name, "value": f"{x.value:.3g}", "term": x.term, "detail": x.detail}
                      for f, x in zip(bank, least)] if least else [],
            "noise": dict(sim.noise_sigma), "notes": notes,
            "derived_rate": derived_rate, "rate_source": rate_source}}

    return PreparedModel(cfg, banks, settings, raw_names,
                         lambda design: [(c, r.inputs(model, raw_names)) for c, r in cases], check)


def _frames(ctx):
    """The frame node of a user's model: its signals on the frame layout of
    the default bench configuration (configs/fly_safe.toml ``[frames]``)."""
    return frames_for(ctx, load_config().required("frames"))
