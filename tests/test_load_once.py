"""A bench configuration is parsed once per workflow and handed down as
objects (issue 24, "load once, pass objects"): generate-firmware parsed
configs/fly_safe.toml nine times (once by the generator, once per
verification case by the twin) before the Bench object."""
import collections
from pathlib import Path

import codegen.config.bench
import sim_harness.sim.config
import tvcfdi.bench
import tvcfdi.fly_safe_firmware as fw
from tvcfdi.bench import load_bench

#: the modules that read a bench configuration file, and the name they read it by
READERS = (codegen.config.bench, sim_harness.sim.config, tvcfdi.bench)


def _counting(monkeypatch):
    """Count the configuration files read by every bench reader, by path."""
    seen = collections.Counter()
    for module in READERS:
        real = module.read_toml

        def read(path, *args, _real=real, **kw):
            seen[str(Path(path))] += 1
            return _real(path, *args, **kw)

        monkeypatch.setattr(module, "read_toml", read)
    return seen


def test_generate_firmware_parses_the_configuration_once(tmp_path, monkeypatch):
    seen = _counting(monkeypatch)
    cases = [("short sine", "sine", None), ("short step", "step", None)]
    summary = fw.generate_fly_safe(out=tmp_path / "out", cases=cases, log=lambda m: None)
    assert summary.bit_exact and len(summary.cases) == 2
    configs = {k: v for k, v in seen.items() if k.endswith("fly_safe.toml")}
    assert list(configs.values()) == [1], seen


def test_the_bench_object_holds_both_views_of_one_parse(monkeypatch):
    seen = _counting(monkeypatch)
    bench = load_bench()
    assert sum(seen.values()) == 1
    assert bench.config.path == bench.path and bench.twin.path == str(bench.path)
    assert bench.config.axes["pitch"]["L_a"] == bench.twin.identified("pitch", "L_a")
    assert load_bench(bench) is bench
