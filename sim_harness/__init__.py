"""sim_harness: the software twin of the Fly Safe TVC bench.

Typical use (a notebook)::

    import sim_harness as sh
    log = sh.simulate(experiment="sine", scenario="scenarios/ps_unit_then_sensor1.toml", seed=1)
    fw = log.firmware_view()          # 1 kHz streams the FDI firmware consumes
    log.save("run.parquet")           # docs/log-format.md; figures: tvcfdi.plots

The plant is written from physics (``plant``/``kernel.c``), independent of
``codegen``; its "true bench" parameters live in ``[axes.*.bench]`` and
``[simulator.*]`` of the configuration.
"""
from sim_harness.sim.config import Config, load_config
from sim_harness.sim.errors import ConfigError, InputFileError, ProfileError, ScenarioError
from sim_harness.sim.faults import Fault, Scenario, load_scenario
from sim_harness.sim.log import SimLog, load_log
from sim_harness.sim.profiles import EXPERIMENTS, Profile, make_profile
from sim_harness.sim.simulator import simulate


__all__ = ["Config", "ConfigError", "EXPERIMENTS", "Fault", "InputFileError", "Profile", "ProfileError",
           "Scenario", "ScenarioError", "SimLog", "load_config", "load_log", "load_scenario", "make_profile",
           "simulate"]
