"""A campaign's directory: manifest, results as Parquet parts, written as they arrive.

Layout of ``DIR``::

    campaign.json        manifest: campaign name, digests of the spec, the bench
                         configuration and the firmware (a resumed run must match)
    firmware/            the generated C and its host library that evaluated the runs
    runs/part-NNNNN.parquet   one row per finished run (ok or failed), in arrival order
    summary.json  timing.json  report.html

Each part is written to a temporary name and renamed, so a killed campaign
loses at most the rows not yet flushed; those runs are simply run again on
resume, and a run already stored is never stored twice.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

MANIFEST = "campaign.json"

_EPISODE = pa.struct([("axis", pa.string()), ("bank", pa.string()), ("start_s", pa.float64()),
                      ("end_s", pa.float64()), ("residuals", pa.list_(pa.string())), ("verdict", pa.string())])
_FAULT = pa.struct([("label", pa.string()), ("axis", pa.string()), ("signal", pa.string()),
                    ("type", pa.string()), ("start_s", pa.float64()), ("stop_s", pa.float64()),
                    ("bank", pa.string()), ("detect_ms", pa.float64()), ("isolate_ms", pa.float64()),
                    ("first_verdict", pa.string()), ("wrong_isolation", pa.bool_()),
                    ("wrong_names", pa.list_(pa.string())), ("coverage", pa.float64()),
                    ("peak_ratio", pa.float64())])
_PEAK = pa.struct([("axis", pa.string()), ("residual", pa.string()), ("peak_ratio", pa.float64()),
                   ("critical_ratio", pa.float64()), ("noise_rms", pa.float64()), ("noise_ratio", pa.float64())])
_LEVEL = pa.struct([("axis", pa.string()), ("residual", pa.string()), ("persistence", pa.int64()),
                    ("level", pa.float64())])
_TIMING = pa.struct([("simulate_s", pa.float64()), ("evaluate_s", pa.float64()), ("metrics_s", pa.float64())])
#: one row per run
SCHEMA = pa.schema([("case", pa.string()), ("seed", pa.int64()), ("ok", pa.bool_()), ("error", pa.string()),
                    ("duration_s", pa.float64()), ("fault_free_s", pa.float64()), ("inhibited_s", pa.float64()),
                    ("false_alarms", pa.list_(_EPISODE)), ("faults", pa.list_(_FAULT)),
                    ("peaks", pa.list_(_PEAK)), ("levels", pa.list_(_LEVEL)), ("timing", _TIMING)])


class StoreError(RuntimeError):
    """The directory cannot hold this campaign (foreign content, other campaign)."""


def _read_rows(parts):
    seen, out = set(), []
    for p in parts:
        for row in pq.read_table(p, schema=SCHEMA).to_pylist():
            key = (row["case"], row["seed"])
            if key not in seen:
                seen.add(key)
                out.append(row)
    return out


def write_atomic(path, data: bytes):
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def write_json(path, obj):
    write_atomic(Path(path), (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


class ResultStore:
    """The results of one campaign in ``directory`` (see the module docstring)."""

    def __init__(self, directory, manifest):
        self.dir = Path(directory)
        self.runs_dir = self.dir / "runs"
        self._open(manifest)
        self.buffer = []

    def _open(self, manifest):
        d = self.dir
        if d.exists() and not d.is_dir():
            raise StoreError(f"--out {d}: a file is there; give a new or empty directory")
        if d.exists() and any(d.iterdir()):
            if not (d / MANIFEST).is_file():
                raise StoreError(f"--out {d}: not empty and not a campaign directory (no {MANIFEST}); "
                                 "give a new or empty directory, nothing was changed")
            old = json.loads((d / MANIFEST).read_text())
            changed = [k for k in ("campaign", "spec_digest", "config_digest", "firmware_digest", "arith",
                                   "metrics_digest") if old.get(k) != manifest.get(k)]
            if changed:
                what = {"campaign": "the campaign name", "spec_digest": "the campaign spec",
                        "config_digest": "the configuration (--config)",
                        "firmware_digest": "the firmware digest", "arith": "the arithmetic",
                        "metrics_digest": "the campaign tool's run/metrics code"}
                raise StoreError(f"--out {d} holds results of another campaign: "
                                 f"{', '.join(what[k] for k in changed)} changed since "
                                 f"(was {', '.join(str(old.get(k))[:16] for k in changed)}); "
                                 "use a new directory to keep both")
        d.mkdir(parents=True, exist_ok=True)
        self.runs_dir.mkdir(exist_ok=True)
        write_json(d / MANIFEST, manifest)

    def _parts(self):
        return sorted(self.runs_dir.glob("part-*.parquet"))

    @staticmethod
    def read(directory):
        """The rows stored in a campaign directory (read only)."""
        return _read_rows(sorted((Path(directory) / "runs").glob("part-*.parquet")))

    def rows(self):
        """Every stored run as a dict, first occurrence of each (case, seed)."""
        return _read_rows(self._parts())


    def done(self):
        return {(r["case"], r["seed"]) for r in self.rows()}

    def append(self, row):
        self.buffer.append(row)

    def flush(self):
        """Write the buffered rows as one new part (atomically)."""
        if not self.buffer:
            return
        parts = self._parts()
        number = int(parts[-1].stem.split("-")[1]) + 1 if parts else 0
        table = pa.Table.from_pylist(self.buffer, schema=SCHEMA)
        sink = pa.BufferOutputStream()
        pq.write_table(table, sink)
        write_atomic(self.runs_dir / f"part-{number:05d}.parquet", sink.getvalue().to_pybytes())
        self.buffer = []
