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


def test_a_campaign_parses_the_configuration_once_for_all_its_runs(tmp_path, monkeypatch):
    """The campaign command reads the bench once: the spec is checked against
    it, the design comes from it, and every run simulates its twin view (was:
    the spec loader, the FDI facts, the design and every run's simulate()
    re-read the file). The firmware is built beforehand (its own generation
    is the test above)."""
    from tvcfdi.campaign.commands import cmd_campaign
    from tvcfdi.main import build_parser

    firmware = tmp_path / "fw"
    fw.generate_fly_safe(out=firmware, cases=[("short sine", "sine", None)], log=lambda m: None)
    spec = tmp_path / "c.toml"
    spec.write_text('[campaign]\nname = "once"\nseeds = { start = 500, count = 3 }\n'
                    '[[case]]\nname = "sine"\nexperiment = "sine"\nduration_s = 2.0\n')
    seen = _counting(monkeypatch)
    args = build_parser().parse_args(["campaign", str(spec), "--out", str(tmp_path / "out"), "--workers", "0",
                              "--no-progress", "--firmware", str(firmware)])
    assert cmd_campaign(args) == 0
    configs = {k: v for k, v in seen.items() if k.endswith("fly_safe.toml")}
    assert list(configs.values()) == [1], seen
