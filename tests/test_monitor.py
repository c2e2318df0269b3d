"""``tvcfdi monitor`` end to end: the monitor feeds the twin's sine with the
3 A power-unit bias of Fig. 16 (f1_PS; here from 1 s so the run stays
short) to the host node on a pty, serves the live page on loopback, and
headless Chromium (Debian's, driven by playwright) must see the pitch
power-stage status go from healthy to "isolated: f1_PS"; the Parquet
recording it leaves holds the samples bit-identical to the float32
reference. Plus the CAN listener against a node on python-can's virtual
bus, and the command's bad input."""
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from codegen.apps.fly_safe import fly_safe_design
from codegen.c.build import ROOT
from codegen.config import load_config
from sim_harness.verify.reference import firmware_inputs, run_float32
from tvcfdi.monitor.recording import load_recording

CHROMIUM = shutil.which("chromium")
BROWSER_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                "--disable-sync", "--no-first-run"]
SCENARIO = """[scenario]
name = "fig16_unit"
description = "Fig. 16's first fault, early: 3 A on f1_PS at 1 s"
experiment = "sine"
mode = "virtual"

[[fault]]
axis = "pitch"
signal = "power_unit"
type = "bias"
magnitude = 3.0
unit = "A"
start_s = 1.0
label = "f1_PS"
"""


def monitor(*args, cwd):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "tvcfdi.main", "monitor", *map(str, args)], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def page_url(proc, timeout=120):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if "page http://127.0.0.1:" in line:
            return line.rsplit("page ", 1)[1].strip()
        if not line and proc.poll() is not None:
            break
    proc.kill()
    raise AssertionError(f"no page URL from the monitor: {proc.stderr.read()}")


@pytest.mark.skipif(not CHROMIUM, reason="Debian chromium not installed (.ci/run installs it)")
def test_page_shows_the_power_unit_fault_isolated(tmp_path):
    playwright = pytest.importorskip("playwright.sync_api")
    (tmp_path / "fig16.toml").write_text(SCENARIO)
    rec = tmp_path / "rec.parquet"
    proc = monitor("--target", "host", "--feed", "sine", "--scenario", "fig16.toml", "--duration", "2.5",
                   "--record", rec, "--http-port", "0", cwd=tmp_path)
    seen = []
    try:
        url = page_url(proc)
        with playwright.sync_playwright() as p, tempfile.TemporaryDirectory() as profile:
            browser = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, headless=True,
                                                           args=BROWSER_ARGS)
            try:
                page = browser.new_page()
                page.goto(url)
                deadline = time.monotonic() + 240
                while time.monotonic() < deadline:
                    text = page.text_content("#state-pitch-power_stage")
                    if not seen or seen[-1] != text:
                        seen.append(text)
                    if text == "isolated: f1_PS":
                        break
                    time.sleep(0.05)
                page.wait_for_timeout(300)
                page.screenshot(path=str(tmp_path / "monitor.png"))
                stats = {n: int(page.text_content(f"#stat-{n}")) for n in ("samples", "rx_crc", "rx_lost")}
                yaw = page.text_content("#state-yaw-power_stage")
                legend = page.text_content("body")
            finally:
                browser.close()
        assert seen[-1] == "isolated: f1_PS", seen
        assert "healthy" in seen[:-1], seen            # the run was watched from before the fault
        assert stats["samples"] > 1000 and stats["rx_crc"] == 0 and stats["rx_lost"] == 0, stats
        assert yaw == "healthy"
        assert "r1_PS [A], threshold 0.29" in legend
    finally:
        deadline = time.monotonic() + 240
        while not rec.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    log = load_recording(rec)
    design = fly_safe_design(load_config())
    assert len(log) == 2500 and np.array_equal(log["seq"], np.arange(2500))
    ref = run_float32(design, firmware_inputs(design, log))
    res = np.column_stack([log[f"{a}.{r}"] for a, _, r in design.residuals]).astype(np.float32)
    st = np.column_stack([log[f"{a}.status_{b}"] for a, b in design.banks])
    assert np.array_equal(res.view(np.uint32), ref.residuals.view(np.uint32))
    assert np.array_equal(st, ref.status)
    assert log.meta["digest"] == design.digest


def test_can_listener_pairs_inputs_and_outputs_of_a_bus(tmp_path):
    """A CAN transport drives the node library over python-can's virtual bus;
    the monitor's listener on the same channel sees every sample's inputs
    and outputs, equal to what the transport got back."""
    import threading

    from sim_harness.verify.transports.links import CanTransport
    from tvcfdi.monitor.sources import CanTelemetry
    import sim_harness as sh
    cfg = load_config()
    design, spec = fly_safe_design(cfg), cfg.required("frames")
    x = firmware_inputs(design, sh.simulate(experiment="sine", duration=0.3, seed=2, progress=False))
    channel = f"mon-{uuid.uuid4().hex[:8]}"
    listener = CanTelemetry(spec, channel, "virtual")
    got = []
    thread = threading.Thread(target=lambda: got.extend(s for s in listener), daemon=True)
    thread.start()
    t = CanTransport(spec, interface="virtual", channel=channel)
    try:
        run = t.run(x)
    finally:
        t.close()
    time.sleep(0.3)
    listener.close()
    thread.join(5)
    assert run.received.all()
    assert [s.seq for s in got] == list(range(x.shape[0]))
    assert np.array_equal(np.array([s.inputs for s in got]), x.astype(np.float32))
    assert np.array_equal(np.array([s.residuals for s in got]).view(np.uint32), run.residuals.view(np.uint32))
    assert np.array_equal(np.array([s.status for s in got]), run.status)


@pytest.mark.parametrize("args, message", [
    (["--target", "host"], "--target.*needs --feed"),
    (["--serial", "/dev/null", "--scenario", "x.toml"], "--scenario.*only with --feed"),
    (["--target", "host", "--feed", "sine", "--scenario", "nope.toml"], "no such file"),
    (["--target", "host", "--feed", "sine", "--record", "taken.parquet"], "exists; the monitor does not overwrite"),
    (["--target", "host", "--feed", "sine", "--record", "rec.csv"], "give a .parquet file"),
    (["--serial", "/nonexistent/tty"], "cannot open"),
])
def test_bad_input_exits_2_and_writes_nothing(tmp_path, args, message):
    import re
    (tmp_path / "taken.parquet").write_bytes(b"mine")
    proc = monitor(*args, cwd=tmp_path)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 2, err
    assert re.search(message, err), err
    assert "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken.parquet"]
    assert (tmp_path / "taken.parquet").read_bytes() == b"mine"
