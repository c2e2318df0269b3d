"""Campaigns under hostile input and concurrent use (issue 23, items 10, 11,
14, 15, 16 and the campaign/compare part of 17): a second writer is refused
naming the holder, parts are never overwritten, corrupted parts are moved
aside and their runs rerun, a spec that would make every run fail is
refused at load, a scheduler that is not there fails at once, and
malformed manifests and summaries exit 2 naming the file and the field."""
import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

import tvcfdi.campaign.runner as runner
from tvcfdi.campaign import load_campaign, run_campaign
from tvcfdi.campaign.store import LOCK, ResultStore, StoreError, read_part
from tvcfdi.main import main as tvcfdi

ROOT = Path(__file__).resolve().parent.parent

SPEC = """
[campaign]
name = "hard"
seeds = [5, 6]

[[case]]
name = "free"
experiment = "sine"
axes = ["pitch", "yaw"]
duration_s = 3.0

[[case]]
name = "beta"
experiment = "sine"
duration_s = 3.0
[[case.fault]]
axis = "pitch"
signal = "beta"
type = "bias"
magnitude = 3.0
unit = "deg"
start_s = 1.5
"""


def write(tmp_path, text, name="c.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


@pytest.fixture(scope="module")
def firmware(tmp_path_factory):
    from tvcfdi.fly_safe_firmware import generate_fly_safe as generate
    out = tmp_path_factory.mktemp("fw") / "fly_safe"
    generate(out=out, cases=[("short sine", "sine", None)], log=lambda m: None)
    return out


def cli(spec, out, firmware, *extra):
    return ["campaign", str(spec), "--out", str(out), "--workers", "0", "--no-progress", "--firmware",
            str(firmware), *extra]


def strip(rows):
    return sorted(({k: v for k, v in r.items() if k != "timing"} for r in rows), key=lambda r: (r["case"], r["seed"]))


# --- 10: one writer per directory, parts never overwritten -----------------------------

HOLDER = """
import fcntl, os, sys, time
fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT, 0o644)
fcntl.flock(fd, fcntl.LOCK_EX)
os.ftruncate(fd, 0)
os.write(fd, f"{os.getpid()}\\n".encode())
print("locked", flush=True)
time.sleep(120)
"""


def test_a_second_writer_is_refused_naming_the_holders_pid(tmp_path, firmware, capsys):
    out = tmp_path / "o"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(out / LOCK)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        assert tvcfdi(cli(write(tmp_path, SPEC), out, firmware)) == 2
        err = capsys.readouterr().err
        assert f"in use by another tvcfdi process (pid {holder.pid})" in err and "Traceback" not in err
        assert sorted(p.name for p in out.iterdir()) == [LOCK]          # nothing written
    finally:
        holder.kill()
        holder.wait()
    # the holder is dead: its lock file stays, naming it, and is taken over
    assert (out / LOCK).read_text().strip() == str(holder.pid)
    assert tvcfdi(cli(write(tmp_path, SPEC), out, firmware)) == 0
    assert len(ResultStore.read(out)) == 4


def test_two_campaigns_at_once_store_every_run_once(tmp_path, firmware):
    spec = write(tmp_path, SPEC)
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "tvcfdi.main", *cli(spec, out, firmware)]
    procs = [subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
             for _ in range(3)]
    results = [(p.wait(timeout=600), p.stderr.read()) for p in procs]
    for code, err in results:
        assert code == 0 or (code == 2 and "in use by another tvcfdi process (pid " in err), err
    assert any(code == 0 for code, _ in results)
    rows = [r for p in sorted((out / "runs").glob("part-*.parquet")) for r in read_part(p)]
    assert sorted((r["case"], r["seed"]) for r in rows) == [("beta", 5), ("beta", 6), ("free", 5), ("free", 6)]


FLUSHER = """
import sys
from pathlib import Path
from tvcfdi.campaign.store import ResultStore
store = ResultStore.__new__(ResultStore)          # a store without the lock: two writers race on purpose
store.runs_dir, store.buffer = Path(sys.argv[1]), []
base = {"ok": True, "error": None, "duration_s": 1.0, "fault_free_s": 1.0, "inhibited_s": 0.0,
        "false_alarms": [], "faults": [], "peaks": [], "levels": [], "roc_false_alarms": [],
        "timing": {"simulate_s": 0.0, "evaluate_s": 0.0, "metrics_s": 0.0}}
for k in range(100):
    store.append(dict(base, case=sys.argv[2], seed=k))
    store.flush()
"""


def test_two_processes_flushing_at_once_lose_no_row(tmp_path):
    """Part numbers chosen by listing then a rename lost rows when two stores raced;
    a part is now published only under a free name."""
    runs = tmp_path / "runs"
    runs.mkdir()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    procs = [subprocess.Popen([sys.executable, "-c", FLUSHER, str(runs), name], env=env) for name in ("a", "b")]
    assert [p.wait(timeout=300) for p in procs] == [0, 0]
    rows = ResultStore.read(tmp_path)
    assert len(rows) == 200 and len(list(runs.glob("part-*.parquet"))) == 200
    assert not list(runs.glob(".part.tmp-*"))


# --- 11: corrupted parts -------------------------------------------------------------------

def truncate(p):
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])


def empty(p):
    p.write_bytes(b"")


def silent_flip(p):
    """Flip the first bit that changes the values read back without a page
    checksum (a flip in a column's data, not in a header or padding)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    data = p.read_bytes()
    clean = pq.read_table(p)
    for k in range(4, len(data) - 8):
        bad = bytearray(data)
        bad[k] ^= 0x01
        try:
            if pq.read_table(pa.BufferReader(bytes(bad))).equals(clean):
                continue
        except (pa.ArrowException, OSError, ValueError):
            continue
        p.write_bytes(bytes(bad))
        return
    raise AssertionError("no silent bit flip found")


def thrift_flip(p):
    """Flip the last bit of the footer whose flip pyarrow reports only as
    "Couldn't deserialize thrift" (the message that named no file)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    data = p.read_bytes()
    for k in range(len(data) - 9, 4, -1):
        bad = bytearray(data)
        bad[k] ^= 0x40
        try:
            pq.read_table(pa.BufferReader(bytes(bad)))
        except (pa.ArrowException, OSError) as exc:
            if "thrift" in str(exc):
                p.write_bytes(bytes(bad))
                return
    raise AssertionError("no thrift-breaking flip found")


@pytest.mark.parametrize("damage", [truncate, empty, silent_flip, thrift_flip],
                         ids=["truncated", "empty", "bit-flip-data", "bit-flip-footer"])
def test_a_corrupted_part_is_named_moved_aside_and_its_runs_rerun(tmp_path, firmware, monkeypatch, damage):
    monkeypatch.setattr(runner, "FLUSH_S", -1.0)          # one part per run
    spec = load_campaign(write(tmp_path, SPEC))
    out = tmp_path / "o"
    whole = run_campaign(spec, out, workers=0, progress=False, firmware_dir=firmware, log=lambda m: None)
    before = strip(ResultStore.read(out))
    part = sorted((out / "runs").glob("part-*.parquet"))[1]
    damage(part)
    with pytest.raises(StoreError, match=str(part)):       # a reader is told which part
        ResultStore.read(out)
    said = []
    again = run_campaign(spec, out, workers=0, progress=False, firmware_dir=firmware, log=said.append)
    moved = out / "runs" / "corrupt" / part.name
    assert moved.exists()
    assert any(str(part) in m and str(moved) in m and "run again" in m for m in said), said
    assert again == whole and strip(ResultStore.read(out)) == before


def test_thresholds_are_not_blocked_by_a_corrupted_part(tmp_path, firmware, monkeypatch, capsys):
    monkeypatch.setattr(runner, "FLUSH_S", -1.0)
    spec = write(tmp_path, SPEC.replace('name = "hard"', 'name = "train"').replace("seeds = [5, 6]",
                                                                                   "seeds = [901, 902]"))
    out = tmp_path / "t.toml"
    args = ["thresholds", str(spec), "--out", str(out), "--workers", "0", "--no-progress", "--firmware",
            str(firmware)]
    assert tvcfdi(args) == 0
    thrift_flip(sorted((tmp_path / "t.toml.runs" / "runs").glob("part-*.parquet"))[0])
    capsys.readouterr()
    assert tvcfdi(args) == 0
    assert "moved to" in capsys.readouterr().err


# --- 14: specs that would make every run fail are refused at load --------------------------

HEAD = '[campaign]\nname="x"\nseeds=[1]\n'
CASE = '[[case]]\nname="a"\nduration_s=3.0\n'
FAULT = '[[case.fault]]\naxis="pitch"\nsignal="theta"\ntype="{type}"\n{size}\nunit="rev"\nstart_s=1.0\n'
BAD = [
    (HEAD + "detect_window_s=1e308\n" + CASE, "campaign.detect_window_s"),
    (HEAD + "recovery_s=1e308\n" + CASE, "campaign.recovery_s"),
    ('[campaign]\nname="x"\nseeds=' + str(list(range(100_001))) + "\n" + CASE, "campaign.seeds"),
    (HEAD + CASE + 'profile={amplitude_deg="big"}\n', "case[a].profile"),
    (HEAD + CASE + "profile={f0_hz=inf}\n", "case[a].profile"),
    (HEAD + '[[case]]\nname="a"\nduration_s=0.3\n', "case[a].duration_s"),
    (HEAD + CASE + FAULT.format(type="bias", size="magnitude=1e308"), "case[a].fault[0].magnitude"),
    (HEAD + CASE + FAULT.format(type="noise", size="sigma=1e308"), "case[a].fault[0].sigma"),
    (HEAD + CASE + 'overrides={"sensors.imu.lag_s"=-1.0}\n', "case[a].overrides.sensors.imu.lag_s"),
    (HEAD + CASE + 'overrides={"axes.pitch.bench.J_e"=-0.85}\n', "case[a].overrides.axes.pitch.bench.J_e"),
    (HEAD + CASE + "[thresholds]\npersistence={r2_ma=[5, 10]}\n", "thresholds.persistence.r2_ma"),
    (HEAD + CASE + "[thresholds]\nnoise_margin={r9_XX=2.0}\n", "thresholds.noise_margin.r9_XX"),
    (HEAD + CASE + "[detectability]\nbeta_deg=[1.0, 2.0]\n", "detectability.beta_deg"),
]


@pytest.mark.parametrize("text, where", BAD, ids=[w for _, w in BAD])
@pytest.mark.parametrize("command", ["campaign", "thresholds"])
def test_a_spec_that_would_fail_every_run_exits_2_naming_the_key(tmp_path, capsys, text, where, command):
    spec = write(tmp_path, text)
    assert tvcfdi([command, str(spec), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert where in err and "Traceback" not in err, err
    assert not (tmp_path / "o").exists() and not (tmp_path / "o.runs").exists()


def test_a_negative_bias_override_stays_allowed():
    c = load_campaign({"campaign": {"name": "x", "seeds": [1]},
                       "case": [{"name": "a", "duration_s": 3.0,
                                 "overrides": {"axes.pitch.bench.potentiometer_bias_m": -4e-4}}]})
    assert c.cases[0].overrides == {"axes.pitch.bench.potentiometer_bias_m": -4e-4}


def test_a_profile_outside_the_spec_folder_is_refused(tmp_path, capsys):
    folder = tmp_path / "specs"
    folder.mkdir()
    csv = tmp_path / "elsewhere.csv"
    csv.write_text("time_s,pitch_deg\n0,0\n3,1\n")
    spec = write(folder, HEAD + f'[[case]]\nname="a"\nexperiment="{csv}"\n')
    assert tvcfdi(["campaign", str(spec), "--out", str(tmp_path / "o")]) == 2
    assert "case[a].experiment" in capsys.readouterr().err
    link = folder / "inside.csv"
    link.symlink_to(csv)                       # a link out of the folder is outside too
    spec.write_text(HEAD + '[[case]]\nname="a"\nexperiment="inside.csv"\n')
    assert tvcfdi(["campaign", str(spec), "--out", str(tmp_path / "o")]) == 2
    assert "outside the spec's folder" in capsys.readouterr().err
    (folder / "ok.csv").write_text(csv.read_text())
    spec.write_text(HEAD + '[[case]]\nname="a"\nexperiment="ok.csv"\n')
    assert load_campaign(spec).cases[0].duration_s == pytest.approx(3.0, abs=2e-3)


@pytest.mark.parametrize("content", ["root:x:0:0:SECRET-TOKEN:/root:/bin/bash\n",
                                     "time_s,pitch_deg\n0,0\n1,SECRET-TOKEN\n",
                                     "time_s,SECRET-TOKEN_deg\n0,0\n1,1\n"])
def test_a_bad_profile_is_reported_by_path_and_error_never_by_content(tmp_path, capsys, content):
    (tmp_path / "p.csv").write_text(content)
    spec = write(tmp_path, HEAD + '[[case]]\nname="a"\nexperiment="p.csv"\n')
    assert tvcfdi(["campaign", str(spec), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "case[a].experiment" in err and "p.csv" in err and "not a usable CSV profile" in err
    assert "SECRET" not in err and "/bin/bash" not in err, err


def test_every_run_failing_exits_non_zero(tmp_path, firmware, monkeypatch, capsys):
    import tvcfdi.campaign.execution as execution

    def broken(*args, **kwargs):
        raise FloatingPointError("solver diverged")

    monkeypatch.setattr(execution, "simulate", broken)
    assert tvcfdi(cli(write(tmp_path, SPEC), tmp_path / "o", firmware)) == 1
    err = capsys.readouterr().err
    assert "every run failed" in err and "solver diverged" in err


# --- 15: thresholds: a short training is said ----------------------------------------------------

def test_a_short_training_campaign_is_warned_of_with_its_figure(tmp_path, firmware, capsys):
    spec = write(tmp_path, SPEC.replace('name = "hard"', 'name = "train"').replace("seeds = [5, 6]", "seeds = [903]"))
    out = tmp_path / "t.toml"
    assert tvcfdi(["thresholds", str(spec), "--out", str(out), "--workers", "0", "--no-progress", "--firmware",
                   str(firmware)]) == 0
    err = capsys.readouterr().err
    rows = ResultStore.read(tmp_path / "t.toml.runs")
    T = sum(r["fault_free_s"] for r in rows)
    assert f"{T:.4g} axis-s of fault-free training time" in err
    assert f"3600 / T = {3600 / T:.3g} times per axis-hour" in err


# --- 16: a scheduler that is not there ------------------------------------------------------------

@pytest.mark.parametrize("address, message", [("tcp://127.0.0.1:1", "cannot connect"),
                                              ("tcp://127.0.0.1:99999", "port 99999 is not in 1..65535"),
                                              ("http://127.0.0.1:8786", "expected tcp://HOST:PORT"),
                                              ("tcp://127.0.0.1", "expected tcp://HOST:PORT")])
def test_a_bad_scheduler_fails_at_once_and_writes_nothing(tmp_path, firmware, capsys, address, message):
    t0 = time.monotonic()
    assert tvcfdi(cli(write(tmp_path, SPEC), tmp_path / "o", firmware, "--scheduler", address)) == 2
    assert time.monotonic() - t0 < 15
    err = capsys.readouterr().err
    assert message in err and "--scheduler" in err and "Traceback" not in err, err
    assert not (tmp_path / "o").exists()


# --- 17: manifests and summaries that are not what they should be ------------------------------------

@pytest.mark.parametrize("manifest, message", [("[]", "a JSON object expected, got list"),
                                               ("null", "a JSON object expected, got NoneType"),
                                               ("{", "not a campaign manifest (JSONDecodeError"),
                                               ('{"campaign": 5}', "field 'campaign' must be a string")])
def test_a_broken_manifest_exits_2_naming_it(tmp_path, firmware, capsys, manifest, message):
    out = tmp_path / "o"
    out.mkdir()
    (out / "campaign.json").write_text(manifest)
    assert tvcfdi(cli(write(tmp_path, SPEC), out, firmware)) == 2
    err = capsys.readouterr().err
    assert f"{out / 'campaign.json'}: " in err and message in err and "Traceback" not in err, err
    assert (out / "campaign.json").read_text() == manifest


GOOD = {"campaign": "c", "firmware_digest": "ab" * 32, "seeds": [1], "detect_window_s": 1.0,
        "totals": {"worst_critical_ratio": None}, "min_detectable": {"beta": 0.5},
        "cases": {"a": {"false_alarms": 0, "fault_free_s": 10.0,
                        "faults": {"beta": {"trials": 2, "detected": 2, "isolated": 1, "wrong_isolations": 0,
                                            "coverage": 0.9, "detect_delay_ms": {"median": 12.0}}}}}}


def _with(path, value):
    out = json.loads(json.dumps(GOOD))
    node = out
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return out


@pytest.mark.parametrize("summary, field", [
    ([], "the file: expected an object, got list"),
    (None, "the file: expected an object, got NoneType"),
    (_with(["firmware_digest"], 7), "firmware_digest: expected str, got int"),
    (_with(["firmware_digest"], None), "firmware_digest: expected str, got NoneType"),
    (_with(["cases"], []), "cases: expected dict, got list"),
    (_with(["cases", "a"], None), "cases.a: expected dict, got NoneType"),
    (_with(["cases", "a", "faults", "beta", "trials"], "2"), "cases.a.faults.beta.trials: expected int, got str"),
    (_with(["cases", "a", "faults", "beta", "coverage"], True), "cases.a.faults.beta.coverage: expected Number"),
    (_with(["totals", "worst_critical_ratio"], {"ratio": 1}), "totals.worst_critical_ratio.axis: missing"),
    (_with(["min_detectable"], {"beta": "small"}), "min_detectable.beta: expected Number or null, got str"),
])
def test_compare_of_a_malformed_summary_exits_2_naming_file_and_field(tmp_path, capsys, summary, field):
    good, bad = tmp_path / "good.json", tmp_path / "bad.json"
    good.write_text(json.dumps(GOOD))
    bad.write_text(json.dumps(summary))
    for args in ([str(good), str(bad)], [str(bad), str(good)]):
        assert tvcfdi(["compare", *args]) == 2
        err = capsys.readouterr().err
        assert f"{bad}: {field}" in err and "Traceback" not in err, err


def test_compare_of_two_different_campaigns_is_refused_or_warned_naming_both(tmp_path, capsys):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps(GOOD))
    b.write_text(json.dumps(dict(GOOD, campaign="other", seeds=[2])))
    assert tvcfdi(["compare", str(a), str(b)]) == 2
    err = capsys.readouterr().err
    assert "different campaigns" in err and "'c' against 'other'" in err and str(a) in err and str(b) in err
    assert tvcfdi(["compare", str(a), str(b), "--different-campaigns"]) == 0
    cap = capsys.readouterr()
    assert "warning" in cap.err and "'c' against 'other'" in cap.err and "seeds differ" in cap.err
    assert "campaign `c` -> `other`" in cap.out
    assert tvcfdi(["compare", str(a), str(a)]) == 0 and "warning" not in capsys.readouterr().err
