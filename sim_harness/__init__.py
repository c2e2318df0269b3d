"""sim_harness: the software twin of the Fly Safe TVC bench.

Typical use (a notebook)::

    import sim_harness as sh
    log = sh.simulate(experiment="sine", scenario="scenarios/ps_unit_then_sensor1.toml", seed=1)
    fw = log.firmware_view()          # 1 kHz streams the FDI firmware consumes
    sh.plots.plot_run(log, "out/")    # figures in the style of the paper's Figs. 9-19

The plant is written from physics (``plant``/``kernel.c``), independent of
``codegen``; its "true bench" parameters live in ``[axes.*.bench]`` and
``[simulator.*]`` of the configuration.
"""
import importlib

from sim_harness.sim.config import Config, load_config
from sim_harness.sim.errors import ConfigError, InputFileError, ProfileError, ScenarioError
from sim_harness.sim.faults import Fault, Scenario, load_scenario
from sim_harness.sim.log import SimLog, load_log
from sim_harness.sim.profiles import EXPERIMENTS, Profile, make_profile
from sim_harness.sim.simulator import simulate


def __getattr__(name):
    """Lazy ``sim_harness.plots`` (:mod:`sim_harness.sim.plots`): it imports
    matplotlib, too heavy for every ``import sim_harness``."""
    if name == "plots":
        return importlib.import_module("sim_harness.sim.plots")
    raise AttributeError(f"module 'sim_harness' has no attribute {name!r}")


__all__ = ["Config", "ConfigError", "EXPERIMENTS", "Fault", "InputFileError", "Profile", "ProfileError",
           "Scenario", "ScenarioError", "SimLog", "load_config", "load_log", "load_scenario", "make_profile",
           "simulate"]
