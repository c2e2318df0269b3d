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
from .config import Config, load_config
from .errors import ConfigError, InputFileError, ProfileError, ScenarioError
from .faults import Fault, Scenario, load_scenario
from .log import SimLog, load_log
from .profiles import EXPERIMENTS, Profile, make_profile
from .simulator import simulate



def __getattr__(name):
    """Lazy submodules: ``sim_harness.plots`` (imports matplotlib) and ``sim_harness.cli``."""
    if name in ("plots", "cli"):
        import importlib
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'sim_harness' has no attribute {name!r}")


__all__ = ["Config", "ConfigError", "EXPERIMENTS", "Fault", "InputFileError", "Profile", "ProfileError",
           "Scenario", "ScenarioError", "SimLog", "load_config", "load_log", "load_scenario", "make_profile",
           "simulate"]
