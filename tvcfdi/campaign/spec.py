"""Campaign files (TOML, docs/campaign-format.md): what to run, checked.

A campaign is a list of cases, each run once per seed. A case is one
simulated experiment of the bench twin (profile, moving axes, duration,
bench overrides) with the faults of a scenario file or of its own
``[[case.fault]]`` tables (the scenario format's ``[[fault]]`` tables). One
fault may give ``magnitudes = [...]`` instead of ``magnitude``: the case
then expands into one case per value, named ``NAME@VALUE``.

Every error names the file, the case and the key (:class:`CampaignError`,
exit 2 on the CLI). What would make every run fail is refused here, before
anything runs: the profile is generated (a CSV profile read: it must lie in
the spec's folder, and its errors name the place, never the file's text),
a run must outlast the FDI's warm-up, windows must fit in the runs,
override values keep the sign of a physical magnitude, and the
``[thresholds]`` tables name residuals of the configuration.
"""
from __future__ import annotations

import hashlib
import inspect
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from codegen.config.values import ConfigError as FDIConfigError
from sim_harness.sim.config import POSITIVE
from sim_harness.sim.errors import InputFileError, ProfileError, ScenarioError, read_toml
from sim_harness.sim.faults import MODES, Scenario, load_scenario, parse_fault
from sim_harness.sim.profiles import EXPERIMENTS, make_profile
from tvcfdi.bench import load_bench
from tvcfdi.campaign.detectability import Edges

ARITHS = ("float32", "q31")
IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
CAMPAIGN_KEYS = {"name", "description", "seeds", "detect_window_s", "recovery_s", "arith"}
DETECTABILITY_KEYS = {"beta_deg", "rate_deg_s", "current_a"}
#: override keys (last part) whose value may change sign: biases, offsets, errors, couplings, phases
SIGNED = re.compile(r"(bias|offset|error|cross_axis|phase)")
CASE_KEYS = {"name", "experiment", "axes", "duration_s", "mode", "profile", "overrides", "fault",
             "scenario", "disturbances"}
THRESHOLD_KEYS = {"margin", "persistence", "persistence_tolerance", "noise_margin"}
MAX_SEEDS = 100_000


class CampaignError(InputFileError):
    """Invalid campaign file: ``field`` is ``case[NAME].key`` or ``campaign.key``."""


@dataclass(frozen=True)
class Case:
    """One expanded case: a scenario (faults in SI) on one experiment."""

    name: str
    experiment: str                 # step | sine | mission | CSV path (resolved)
    axes: tuple
    duration_s: float               # the run's length (s)
    scenario: Scenario
    profile: dict = field(default_factory=dict)
    overrides: dict = field(default_factory=dict)
    base: str = ""                  # name before a magnitude sweep expansion
    swept: tuple | None = None      # (fault label, magnitude as written, unit) of a sweep

    def plain(self):
        """JSON-able description (hashed into the spec digest)."""
        faults = [{k: (v if not (isinstance(v, float) and math.isinf(v)) else None)
                   for k, v in vars(f).items()} for f in self.scenario.faults]
        return {"name": self.name, "experiment": self.experiment, "axes": list(self.axes),
                "duration_s": self.duration_s, "mode": self.scenario.mode, "profile": self.profile,
                "overrides": self.overrides, "faults": faults,
                "disturbances": self.scenario.disturbances, "swept": list(self.swept) if self.swept else None}


@dataclass(frozen=True)
class ThresholdRule:
    """``[thresholds]``: threshold = margin x the firmware counter's critical level;
    persistence from the candidates (the shortest within ``tolerance`` of the lowest threshold)."""

    margin: float = 1.25
    persistence: dict | None = None        # residual name (or "*") -> tuple of candidates
    tolerance: float = 0.1
    noise_margin: dict | None = None       # residual name (or "*") -> margin of its noise level (default: margin)

    def noise_margin_of(self, name):
        """The margin on the fault-free noise rms of residual ``name``."""
        table = self.noise_margin or {}
        return table.get(name, table.get("*", self.margin))


@dataclass(frozen=True)
class Campaign:
    name: str
    seeds: tuple
    cases: tuple
    detect_window_s: float = 1.0
    recovery_s: float = 1.0
    arith: str = "float32"
    description: str = ""
    thresholds: ThresholdRule = ThresholdRule()
    path: str = "<memory>"
    edges: Edges = Edges()          # bins of the detectability map

    @property
    def digest(self):
        """sha256 of the expanded campaign: a resumed run must match it."""
        plain = {"name": self.name, "seeds": list(self.seeds), "detect_window_s": self.detect_window_s,
                 "recovery_s": self.recovery_s, "arith": self.arith, "detectability": self.edges.plain(),
                 "cases": [c.plain() for c in self.cases]}
        return hashlib.sha256(json.dumps(plain, sort_keys=True).encode()).hexdigest()

    def runs(self):
        """Every ``(case, seed)`` of the campaign, in order."""
        return [(c, s) for c in self.cases for s in self.seeds]


def _err(path, where, message):
    return CampaignError(path, where, message)


def _number(path, where, v, positive=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise _err(path, where, f"expected a finite number, got {v!r}")
    if positive and v <= 0:
        raise _err(path, where, f"must be > 0, got {v!r}")
    return float(v)


def _seeds(path, v):
    where = "campaign.seeds"
    if isinstance(v, dict):
        extra = set(v) - {"start", "count"}
        if extra or "count" not in v:
            raise _err(path, where, "expected { start = N, count = M } or a list of integers")
        start, count = v.get("start", 0), v["count"]
        for key, val in (("start", start), ("count", count)):
            if isinstance(val, bool) or not isinstance(val, int) or val < (1 if key == "count" else 0):
                raise _err(path, f"{where}.{key}", f"expected an integer >= {1 if key == 'count' else 0}, "
                                                   f"got {val!r}")
        if count > MAX_SEEDS:
            raise _err(path, f"{where}.count", f"{count} seeds: at most {MAX_SEEDS}")
        return tuple(range(start, start + count))
    if isinstance(v, list) and v:
        if len(v) > MAX_SEEDS:
            raise _err(path, where, f"{len(v)} seeds: at most {MAX_SEEDS}")
        if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in v):
            raise _err(path, where, "seeds must be non-negative integers")
        if len(set(v)) != len(v):
            raise _err(path, where, "seeds repeat")
        return tuple(v)
    raise _err(path, where, f"expected {{ start = N, count = M }} or a non-empty list, got {v!r}")


def _resolve(path, spec_dir, name):
    """A file named in the spec: relative to the spec's folder, else to the working directory."""
    p = Path(name)
    if not p.is_absolute() and (spec_dir / p).exists():
        return spec_dir / p
    return p


def _inside(spec_dir, p):
    """Does ``p`` (symbolic links followed) lie in the spec's folder?"""
    try:
        Path(p).resolve().relative_to(Path(spec_dir).resolve())
        return True
    except ValueError:
        return False


#: a CSV profile error's place kept in a message: lines and the time column, never a header's text
_PLACE = re.compile(r"^(line \d+(, column time_s)?|<[a-z]+>|time_s)$")


def _profile_error(exc):
    """A profile error without the file's content: its place (when it is a
    line or a fixed part) and the kind of error (the message up to its detail)."""
    place = exc.field if _PLACE.match(str(exc.field)) else "header"
    kind = re.split(r" \(|: |; ", exc.message, maxsplit=1)[0]
    return f"{place}: {kind}"


def _check_overrides(path, where, overrides, sim_config):
    """Each dotted key must exist in the bench configuration, with a value of the same kind."""
    if not isinstance(overrides, dict):
        raise _err(path, where, "expected a table of dotted keys")
    for key, value in overrides.items():
        node = sim_config.data
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                raise _err(path, f"{where}.{key}", "unknown configuration key (the overrides name "
                                                   "existing keys of the bench configuration)")
            node = node[part]
        if isinstance(node, dict):
            raise _err(path, f"{where}.{key}", "names a table; override its keys one by one")
        number = lambda x: isinstance(x, (int, float)) and not isinstance(x, bool)
        if number(node):
            v = _number(path, f"{where}.{key}", value)
            if key in POSITIVE and v <= 0:
                raise _err(path, f"{where}.{key}", f"must be > 0, got {value!r}")
            if node >= 0 and v < 0 and not SIGNED.search(key.rsplit(".", 1)[-1]):
                raise _err(path, f"{where}.{key}", f"must be >= 0 (a physical magnitude; the configuration "
                                                   f"has {node!r}), got {value!r}")
        elif type(node) is not type(value):
            raise _err(path, f"{where}.{key}", f"expected a {type(node).__name__} like the configuration's "
                                               f"{node!r}, got {value!r}")


def _duration(path, where, experiment, duration, profile, axes, sim_config):
    """The run's duration (s), from the profile generated as a run generates it
    (seeded profiles with their default seed): every parameter is tried here."""
    key = f"{where}.profile" if experiment in EXPERIMENTS else f"{where}.experiment"
    try:
        prof = make_profile(experiment, sim_config.sample_period, duration, axes=tuple(axes),
                            all_axes=sim_config.axes, **profile)
        if not all(np.isfinite(v).all() for v in prof.values.values()):
            raise ProfileError("<experiment>", experiment, "the profile is not finite")
    except ProfileError as exc:
        if experiment in EXPERIMENTS:
            raise _err(path, key, f"bad parameters for {experiment!r}: {exc.message}") from None
        raise _err(path, key, f"{experiment}: not a usable CSV profile ({_profile_error(exc)})") from None
    except (TypeError, ValueError, ArithmeticError) as exc:
        raise _err(path, key, f"bad parameters for {experiment!r}: {type(exc).__name__}") from None
    if duration is not None:
        return duration
    return float(prof.time.size * sim_config.sample_period)


def _faults(path, where, raw, axes):
    """Parse ``[[case.fault]]``; returns (list of sweeps, index of the swept fault or None)."""
    if not isinstance(raw, list):
        raise _err(path, f"{where}.fault", "use [[case.fault]] (an array of tables)")
    swept, values = None, None
    entries = []
    for i, e in enumerate(raw):
        if not isinstance(e, dict):
            raise _err(path, f"{where}.fault[{i}]", "must be a table")
        if "magnitudes" in e:
            if swept is not None:
                raise _err(path, f"{where}.fault[{i}].magnitudes", "only one fault of a case may be swept")
            if "magnitude" in e:
                raise _err(path, f"{where}.fault[{i}]", "give magnitude or magnitudes, not both")
            values = e["magnitudes"]
            if not isinstance(values, list) or not values:
                raise _err(path, f"{where}.fault[{i}].magnitudes", "expected a non-empty list of numbers")
            values = [_number(path, f"{where}.fault[{i}].magnitudes", v) for v in values]
            if len(set(values)) != len(values):
                raise _err(path, f"{where}.fault[{i}].magnitudes", "values repeat")
            swept = i
        entries.append(e)
    try:
        if swept is None:
            return [(None, tuple(parse_fault(e, f"{where}.fault[{i}]", path, axes)
                                 for i, e in enumerate(entries)))], None
        out = []
        for v in values:
            faults = []
            for i, e in enumerate(entries):
                if i == swept:
                    e = {k: x for k, x in e.items() if k != "magnitudes"} | {"magnitude": v}
                faults.append(parse_fault(e, f"{where}.fault[{i}]", path, axes))
            out.append((v, tuple(faults)))
        return out, swept
    except ScenarioError as exc:
        raise _err(path, exc.field, exc.message) from None


def _value_name(v):
    return f"{v:g}"


def _case(path, spec_dir, i, raw, sim_config, names, warmup_s):
    where = f"case[{i}]"
    if not isinstance(raw, dict):
        raise _err(path, where, "must be a table")
    name = raw.get("name")
    if not isinstance(name, str) or not IDENTIFIER.match(name):
        raise _err(path, f"{where}.name", f"expected an identifier (letters, digits, _), got {name!r}")
    where = f"case[{name}]"
    if name in names:
        raise _err(path, f"{where}.name", "repeats an earlier case's name")
    names.add(name)
    for key in raw:
        if key not in CASE_KEYS:
            raise _err(path, f"{where}.{key}", f"unknown key; allowed: {sorted(CASE_KEYS)}")
    axes_all = tuple(sim_config.data.get("axes", {}) or ("pitch", "yaw"))
    scen = None
    if "scenario" in raw:
        if "fault" in raw or "mode" in raw or "disturbances" in raw:
            raise _err(path, f"{where}.scenario", "a case names a scenario or lists faults/mode/disturbances, "
                                                  "not both")
        spath = _resolve(path, spec_dir, raw["scenario"]) if isinstance(raw["scenario"], str) else None
        if spath is None:
            raise _err(path, f"{where}.scenario", "expected a file path")
        try:
            scen = load_scenario(spath, axes_all)
        except ScenarioError as exc:
            raise _err(path, f"{where}.scenario", str(exc)) from None
    experiment = raw.get("experiment", scen.experiment if scen and scen.experiment else "sine")
    if not isinstance(experiment, str):
        raise _err(path, f"{where}.experiment", "expected step | sine | mission or a CSV path")
    if experiment not in EXPERIMENTS:
        experiment = str(_resolve(path, spec_dir, experiment))
        if not Path(experiment).exists():
            raise _err(path, f"{where}.experiment", f"unknown experiment {raw.get('experiment')!r}: choose one "
                                                    f"of step, sine, mission or an existing CSV file")
        if not _inside(spec_dir, experiment):
            raise _err(path, f"{where}.experiment", f"{raw.get('experiment')!r} is outside the spec's folder "
                                                    f"{spec_dir}: copy the CSV profile next to the spec")
    elif EXPERIMENTS[experiment].kind != "position":
        raise _err(path, f"{where}.experiment", f"{experiment!r} is an identification profile, not an FDI run")
    axes = raw.get("axes", ["pitch"])
    if (not isinstance(axes, list) or not axes or not all(a in axes_all for a in axes)
            or len(set(axes)) != len(axes)):
        raise _err(path, f"{where}.axes", f"expected a non-empty list of distinct axes from {list(axes_all)}, "
                                          f"got {axes!r}")
    profile = raw.get("profile", {})
    if not isinstance(profile, dict):
        raise _err(path, f"{where}.profile", "expected a table of the experiment's keyword parameters")
    if experiment in EXPERIMENTS:
        params = inspect.signature(EXPERIMENTS[experiment].generator).parameters
        for key in profile:
            if key not in params or key == "t":
                raise _err(path, f"{where}.profile.{key}", f"not a parameter of {experiment!r}; allowed: "
                                                           f"{[p for p in params if p != 't']}")
    elif profile:
        raise _err(path, f"{where}.profile", "a CSV profile takes no parameters")
    overrides = raw.get("overrides", {})
    _check_overrides(path, f"{where}.overrides", overrides, sim_config)
    duration = raw.get("duration_s", scen.duration if scen else None)
    if duration is not None:
        duration = _number(path, f"{where}.duration_s", duration, positive=True)
    duration = _duration(path, where, experiment, duration, profile, axes, sim_config)
    if duration <= warmup_s:
        raise _err(path, f"{where}.duration_s", f"the run ({duration:g} s) ends within the FDI's warm-up "
                                                f"({warmup_s:g} s: inhibit window and start-up trim); nothing "
                                                "would be measured")
    if scen is not None:
        sweeps, swept = [(None, scen.faults)], None
        mode, dist = scen.mode, scen.disturbances
    else:
        mode = raw.get("mode", "virtual")
        if mode not in MODES:
            raise _err(path, f"{where}.mode", f"must be one of {list(MODES)}, got {mode!r}")
        dist = raw.get("disturbances", {})
        try:
            load_scenario({"disturbances": dist}, axes_all)
        except ScenarioError as exc:
            raise _err(path, f"{where}.{exc.field}", exc.message) from None
        sweeps, swept = _faults(path, where, raw.get("fault", []), axes_all)
    cases = []
    for value, faults in sweeps:
        for k, f in enumerate(faults):
            if f.start_s >= duration:
                key = "scenario" if scen is not None else f"fault[{k}].start_s"
                raise _err(path, f"{where}.{key}", f"a fault starts at {f.start_s:g} s, at or after the run's "
                                                   f"end ({duration:g} s)")
        cname = name if value is None else f"{name}@{_value_name(value)}"
        sw = None
        if value is not None:
            f = faults[swept]
            e = raw["fault"][swept]
            sw = (f.label or f.signal, value, e.get("unit", ""))
        scenario = Scenario(cname, "", mode, experiment, duration, faults, dict(dist), str(path))
        cases.append(Case(cname, experiment, tuple(axes), duration, scenario, dict(profile), dict(overrides),
                          name, sw))
    return cases


def _per_residual(raw, where, parse):
    """``{residual or "*": parse(key, value)}`` of a value for every residual or
    a table of residual -> value (None when absent)."""
    if raw is None:
        return None
    items = raw.items() if isinstance(raw, dict) else [("*", raw)]
    return {name: parse(where + ("" if name == "*" else "." + name), val) for name, val in items}


def _threshold_rule(path, raw, residuals):
    if raw is None:
        return ThresholdRule()
    if not isinstance(raw, dict):
        raise _err(path, "thresholds", "must be a table")
    for key in raw:
        if key not in THRESHOLD_KEYS:
            raise _err(path, f"thresholds.{key}", f"unknown key; allowed: {sorted(THRESHOLD_KEYS)}")
    margin = _number(path, "thresholds.margin", raw.get("margin", 1.25), positive=True)
    if margin < 1:
        raise _err(path, "thresholds.margin", f"{margin} < 1 would place thresholds below the fault-free level")
    tol = _number(path, "thresholds.persistence_tolerance", raw.get("persistence_tolerance", 0.1))
    if tol < 0:
        raise _err(path, "thresholds.persistence_tolerance", "must be >= 0")

    def candidates(key, val):
        vals = val if isinstance(val, list) else [val]
        if not vals or not all(isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 65535 for v in vals):
            raise _err(path, key, f"expected an integer in [1, 65535] or a list of them, got {val!r}")
        return tuple(sorted(set(vals)))

    def noise_margin(key, val):
        m = _number(path, key, val, positive=True)
        if m < 1:
            raise _err(path, key, f"{val} < 1 would place a noise level below the fault-free level")
        return m

    table = _per_residual(raw.get("persistence"), "thresholds.persistence", candidates)
    noise_table = _per_residual(raw.get("noise_margin"), "thresholds.noise_margin", noise_margin)
    for key, tab in (("persistence", table), ("noise_margin", noise_table)):
        for name in tab or ():
            if name != "*" and name not in residuals:
                raise _err(path, f"thresholds.{key}.{name}", f"not a residual of the configuration; "
                                                            f"residuals: {sorted(residuals)} (or \"*\")")
    return ThresholdRule(margin, table, tol, noise_table)


def _edges(path, raw):
    """``[detectability]``: lower bin edges, increasing from 0."""
    if raw is None:
        return Edges()
    if not isinstance(raw, dict):
        raise _err(path, "detectability", "must be a table")
    out = {}
    for key, val in raw.items():
        if key not in DETECTABILITY_KEYS:
            raise _err(path, f"detectability.{key}", f"unknown key; allowed: {sorted(DETECTABILITY_KEYS)}")
        if not isinstance(val, list) or not 1 <= len(val) <= 64:
            raise _err(path, f"detectability.{key}", "expected a list of 1 to 64 lower bin edges")
        vals = [_number(path, f"detectability.{key}", v) for v in val]
        if vals[0] != 0 or any(b <= a for a, b in zip(vals, vals[1:])):
            raise _err(path, f"detectability.{key}", f"edges must start at 0 and increase, got {val!r}")
        out[key] = tuple(vals)
    return Edges(**out)


def _fdi_facts(path, cfg):
    """``(warm-up s, residual names)`` of the configuration's FDI (``cfg``: its
    :class:`codegen.config.BenchConfig`)."""
    try:
        fdi = cfg.required("fdi")
    except FDIConfigError as exc:
        raise _err(path, "<configuration>", str(exc)) from None
    return fdi.settle_samples * cfg.sample_time, set(fdi.residuals)


def load_campaign(source, config=None):
    """Read and check a campaign file (or a dict); ``config`` is the bench
    configuration its overrides are checked against: a :class:`tvcfdi.bench.Bench`
    (read once by the caller) or its path (default: the built-in)."""
    if isinstance(source, dict):
        data, path, spec_dir = source, "<memory>", Path.cwd()
    else:
        path = str(source)
        data = read_toml(source, CampaignError)
        spec_dir = Path(source).resolve().parent
    try:
        bench = load_bench(config)
    except (FDIConfigError, InputFileError) as exc:
        raise _err(path, "<configuration>", str(exc)) from None
    sim_config = bench.twin
    warmup_s, residuals = _fdi_facts(path, bench.config)
    for key in data:
        if key not in ("campaign", "case", "thresholds", "detectability"):
            raise _err(path, key, "unknown table; expected [campaign], [[case]], [thresholds], [detectability]")
    head = data.get("campaign")
    if not isinstance(head, dict):
        raise _err(path, "campaign", "missing table [campaign]")
    for key in head:
        if key not in CAMPAIGN_KEYS:
            raise _err(path, f"campaign.{key}", f"unknown key; allowed: {sorted(CAMPAIGN_KEYS)}")
    name = head.get("name")
    if not isinstance(name, str) or not IDENTIFIER.match(name):
        raise _err(path, "campaign.name", f"expected an identifier, got {name!r}")
    if "seeds" not in head:
        raise _err(path, "campaign.seeds", "missing")
    seeds = _seeds(path, head["seeds"])
    window = _number(path, "campaign.detect_window_s", head.get("detect_window_s", 1.0), positive=True)
    recovery = _number(path, "campaign.recovery_s", head.get("recovery_s", 1.0))
    if recovery < 0:
        raise _err(path, "campaign.recovery_s", "must be >= 0")
    arith = head.get("arith", "float32")
    if arith not in ARITHS:
        raise _err(path, "campaign.arith", f"must be one of {list(ARITHS)}, got {arith!r}")
    raw_cases = data.get("case")
    if not isinstance(raw_cases, list) or not raw_cases:
        raise _err(path, "case", "expected one or more [[case]] tables")
    names, cases = set(), []
    for i, raw in enumerate(raw_cases):
        cases += _case(path, spec_dir, i, raw, sim_config, names, warmup_s)
    longest = max(c.duration_s for c in cases)
    for key, val in (("detect_window_s", window), ("recovery_s", recovery)):
        if val > longest:
            raise _err(path, f"campaign.{key}", f"{val:g} s is longer than the longest run ({longest:g} s)")
    return Campaign(name, seeds, tuple(cases), window, recovery, arith, str(head.get("description", "")),
                    _threshold_rule(path, data.get("thresholds"), residuals), path,
                    _edges(path, data.get("detectability")))
