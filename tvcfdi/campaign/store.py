"""A campaign's directory: manifest, results as Parquet parts, written as they arrive.

Layout of ``DIR``::

    campaign.json        manifest: campaign name, digests of the spec, the bench
                         configuration and the firmware (a resumed run must match)
    .tvcfdi-lock         the writer's lock (flock(2), holding its pid)
    firmware/            the generated C and its host library that evaluated the runs
    runs/part-NNNNN.parquet   one row per finished run (ok or failed), in arrival order
    runs/corrupt/        parts found unreadable, moved aside (their runs are run again)
    tables/*.parquet     the results as flat tables (:mod:`tvcfdi.campaign.tables`)
    summary.json  timing.json  report.html

One writer at a time: :class:`ResultStore` takes an exclusive ``flock`` on
``.tvcfdi-lock`` before it writes anything, and a second writer is refused
naming the holder's pid. The kernel drops the lock when its process ends,
however it ends, so the lock of a dead process is simply taken over.

Each part is written whole to a temporary file created with ``O_EXCL``
and published under the next free number with ``link(2)``, which fails
rather than replace an existing part: a killed campaign loses at most the
rows not yet flushed (run again on resume), no part is ever overwritten,
and a run already stored is never stored twice. Parts carry Parquet page
checksums; a part that cannot be read (truncated, emptied, a flipped bit)
is named, moved to ``runs/corrupt/`` and its runs are run again.
"""
from __future__ import annotations

import errno
import fcntl
import json
import os
import secrets
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from codegen.config.files import write_atomic

MANIFEST = "campaign.json"
LOCK = ".tvcfdi-lock"
#: keys of the manifest a resumed campaign must match, and what each stands for
MATCHED = {"campaign": "the campaign name", "spec_digest": "the campaign spec",
           "config_digest": "the configuration (--config)", "firmware_digest": "the firmware digest",
           "arith": "the arithmetic", "metrics_digest": "the campaign tool's run/metrics code"}

_EPISODE = pa.struct([("axis", pa.string()), ("bank", pa.string()), ("start_s", pa.float64()),
                      ("end_s", pa.float64()), ("residuals", pa.list_(pa.string())), ("verdict", pa.string())])
_REGION = pa.struct([("beta_bin", pa.int64()), ("rate_bin", pa.int64()), ("current_bin", pa.int64()),
                     ("seconds", pa.float64()), ("alarm_s", pa.float64()), ("isolated_s", pa.float64())])
_FAULT = pa.struct([("label", pa.string()), ("axis", pa.string()), ("signal", pa.string()),
                    ("type", pa.string()), ("magnitude", pa.float64()), ("unit", pa.string()),
                    ("magnitude_si", pa.float64()), ("unit_si", pa.string()),
                    ("start_s", pa.float64()), ("stop_s", pa.float64()),
                    ("bank", pa.string()), ("detect_ms", pa.float64()), ("isolate_ms", pa.float64()),
                    ("first_verdict", pa.string()), ("wrong_isolation", pa.bool_()),
                    ("wrong_names", pa.list_(pa.string())), ("coverage", pa.float64()),
                    ("peak_ratio", pa.float64()), ("detect_scale", pa.float64()),
                    ("roc_detect_ms", pa.list_(pa.float64())), ("regions", pa.list_(_REGION))])
_PEAK = pa.struct([("axis", pa.string()), ("residual", pa.string()), ("peak_ratio", pa.float64()),
                   ("critical_ratio", pa.float64()), ("noise_rms", pa.float64()), ("noise_ratio", pa.float64())])
_LEVEL = pa.struct([("axis", pa.string()), ("residual", pa.string()), ("persistence", pa.int64()),
                    ("level", pa.float64())])
_ROC_FA = pa.struct([("axis", pa.string()), ("bank", pa.string()), ("episodes", pa.list_(pa.int64()))])
_TIMING = pa.struct([("simulate_s", pa.float64()), ("evaluate_s", pa.float64()), ("metrics_s", pa.float64())])
#: one row per run
SCHEMA = pa.schema([("case", pa.string()), ("seed", pa.int64()), ("ok", pa.bool_()), ("error", pa.string()),
                    ("duration_s", pa.float64()), ("fault_free_s", pa.float64()), ("inhibited_s", pa.float64()),
                    ("false_alarms", pa.list_(_EPISODE)), ("faults", pa.list_(_FAULT)),
                    ("peaks", pa.list_(_PEAK)), ("levels", pa.list_(_LEVEL)),
                    ("roc_false_alarms", pa.list_(_ROC_FA)), ("timing", _TIMING)])


class StoreError(RuntimeError):
    """The directory cannot hold this campaign (foreign content, other campaign, in use)."""


def read_part(path):
    """The rows of one part; :class:`StoreError` naming it when it cannot be read."""
    try:
        rows = pq.read_table(path, schema=SCHEMA, page_checksum_verification=True).to_pylist()
    except (pa.ArrowException, OSError, ValueError) as exc:
        first = (str(exc).strip().splitlines() or [""])[0][:200]
        raise StoreError(f"{path}: not a readable result part ({type(exc).__name__}: {first})") from None
    if any(not isinstance(r["case"], str) or not isinstance(r["seed"], int) or r["ok"] is None for r in rows):
        raise StoreError(f"{path}: a row without case, seed or ok")
    return rows


def _read_rows(parts, corrupt=None):
    """First occurrence of each (case, seed) over ``parts``; an unreadable part
    raises, or is handed to ``corrupt(path, error)`` and skipped."""
    seen, out = set(), []
    for p in parts:
        try:
            rows = read_part(p)
        except StoreError as exc:
            if corrupt is None:
                raise
            corrupt(p, exc)
            continue
        for row in rows:
            key = (row["case"], row["seed"])
            if key not in seen:
                seen.add(key)
                out.append(row)
    return out


def write_json(path, obj):
    write_atomic(Path(path), (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def read_manifest(directory):
    """The manifest of a campaign directory as a dict; :class:`StoreError`
    naming the file and what is wrong (not JSON, not an object, a field not a string)."""
    path = Path(directory) / MANIFEST
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise StoreError(f"{path}: not a campaign manifest ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict):
        raise StoreError(f"{path}: not a campaign manifest (a JSON object expected, got {type(data).__name__})")
    for key in MATCHED:
        if key in data and not isinstance(data[key], str):
            raise StoreError(f"{path}: field {key!r} must be a string, got {type(data[key]).__name__}")
    return data


class DirectoryLock:
    """An exclusive ``flock`` on ``directory/.tvcfdi-lock`` for this process (see the module docstring)."""

    def __init__(self, directory):
        self.path = Path(directory) / LOCK
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            if exc.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise StoreError(f"--out {self.path.parent} is in use by another tvcfdi process (pid {holder}); "
                                 "wait for it to finish or use another directory") from None
            raise StoreError(f"--out {self.path.parent}: cannot lock {self.path} ({exc.strerror})") from None
        self.previous = os.pread(fd, 64, 0).decode(errors="replace").strip()
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self.fd = fd

    def release(self):
        if self.fd is not None:
            os.close(self.fd)     # drops the flock
            self.fd = None


class ResultStore:
    """The results of one campaign in ``directory`` (see the module docstring),
    locked for this process until :meth:`close`. ``log`` is told of parts moved aside."""

    def __init__(self, directory, manifest, log=print):
        self.dir = Path(directory)
        self.runs_dir = self.dir / "runs"
        self.log = log
        self.lock = None
        self.manifest = manifest
        self._open(manifest)
        self.buffer = []

    def _open(self, manifest):
        d = self.dir
        if d.exists() and not d.is_dir():
            raise StoreError(f"--out {d}: a file is there; give a new or empty directory")
        if d.exists() and any(p.name != LOCK for p in d.iterdir()) and not (d / MANIFEST).is_file():
            raise StoreError(f"--out {d}: not empty and not a campaign directory (no {MANIFEST}); "
                             "give a new or empty directory, nothing was changed")
        d.mkdir(parents=True, exist_ok=True)
        self.lock = DirectoryLock(d)
        try:
            if (d / MANIFEST).is_file():
                old = read_manifest(d)
                changed = [k for k in MATCHED if old.get(k) != manifest.get(k)]
                if changed:
                    raise StoreError(f"--out {d} holds results of another campaign: "
                                     f"{', '.join(MATCHED[k] for k in changed)} changed since "
                                     f"(was {', '.join(str(old.get(k))[:16] for k in changed)}); "
                                     "use a new directory to keep both")
            write_json(d / MANIFEST, manifest)
            self.runs_dir.mkdir(exist_ok=True)
        except BaseException:
            self.close()
            raise

    def close(self):
        """Release the directory's lock."""
        if self.lock is not None:
            self.lock.release()
            self.lock = None

    def _parts(self):
        return sorted(self.runs_dir.glob("part-*.parquet"))

    @staticmethod
    def read(directory):
        """The rows stored in a campaign directory (read only; an unreadable part raises)."""
        return _read_rows(sorted((Path(directory) / "runs").glob("part-*.parquet")))

    def _set_aside(self, path, error):
        """Move an unreadable part to runs/corrupt/ (a free name there) and say so."""
        dest_dir = self.runs_dir / "corrupt"
        dest_dir.mkdir(exist_ok=True)
        dest, k = dest_dir / path.name, 1
        while dest.exists():
            dest, k = dest_dir / f"{path.stem}.{k}{path.suffix}", k + 1
        os.replace(path, dest)
        self.log(f"{error}; moved to {dest}, its runs will be run again")

    def rows(self):
        """Every stored run as a dict, first occurrence of each (case, seed);
        unreadable parts are moved aside (see the module docstring)."""
        return _read_rows(self._parts(), self._set_aside)

    def done(self):
        return {(r["case"], r["seed"]) for r in self.rows()}

    def append(self, row):
        self.buffer.append(row)

    def flush(self):
        """Write the buffered rows as one new part (whole, never over another)."""
        if not self.buffer:
            return
        table = pa.Table.from_pylist(self.buffer, schema=SCHEMA)
        sink = pa.BufferOutputStream()
        pq.write_table(table, sink, write_page_checksum=True)
        data = sink.getvalue().to_pybytes()
        tmp = self.runs_dir / f".part.tmp-{os.getpid()}-{secrets.token_hex(4)}"
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            parts = self._parts()
            number = int(parts[-1].stem.split("-")[1]) + 1 if parts else 0
            while True:
                try:
                    os.link(tmp, self.runs_dir / f"part-{number:05d}.parquet")
                    break
                except FileExistsError:
                    number += 1
        finally:
            tmp.unlink(missing_ok=True)
        self.buffer = []
