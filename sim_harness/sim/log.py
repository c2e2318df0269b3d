"""The simulation log: named columns at the log rate, Parquet (the native
file, units and descriptions in its schema), NPZ and CSV files, and the 1 kHz
firmware view.  The format is documented in docs/log-format.md.

Columns are ``time``, ``tick`` and ``<axis>.<signal>``; injected faults are
``<axis>.fault.<signal>`` (the deviation added to that reading).  Firmware
values update on tick rows (``tick == 1``) and are held on the rows between.
"""
from __future__ import annotations

import csv
import json
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import LogError
from .files import write_atomic

FORMAT_VERSION = 1

# signal -> (unit, description); the same table generates docs/log-format.md
SIGNALS = {
    # commands
    "beta_ref": ("rad", "deflection command (before the firmware clamp)"),
    "counts_ref": ("count", "position set-point sent to the Teensy, encoder ticks"),
    "theta_ref": ("rad", "counts_ref as motor angle"),
    "omega_cmd": ("rad/s", "Teensy speed set-point to the drive (PWM-quantised)"),
    # FDI inputs, as the firmware consumes them at 1 kHz
    "i_ref": ("A", "current demand reading, 50 Hz biquad"),
    "i_meas_1": ("A", "first current sensor, 50 Hz biquad"),
    "i_meas_2": ("A", "second current sensor, 50 Hz biquad"),
    "theta": ("rad", "encoder angle, counts * 2 pi / 2000"),
    "theta_dot_f": ("rad/s", "encoder derivative, 25 Hz biquad"),
    "beta": ("rad", "IMU/EKF deflection estimate (as received)"),
    "y_a": ("m", "potentiometer stroke, 50 Hz biquad"),
    # raw readings
    "i_ref_raw": ("A", "current demand reading, ADC, unfiltered"),
    "i_meas_1_raw": ("A", "first current sensor, ADC, unfiltered"),
    "i_meas_2_raw": ("A", "second current sensor (1.1 x first + noise), unfiltered"),
    "counts": ("count", "encoder counts read by the firmware (faulty if theta is faulted)"),
    "counts_loop": ("count", "encoder counts the position loop used (healthy in virtual mode)"),
    "theta_dot_raw": ("rad/s", "backward difference of the counts"),
    "beta_raw": ("rad", "IMU/EKF estimate as received (same as beta)"),
    "y_a_raw": ("m", "potentiometer, ADC, unfiltered"),
    "limit_pos": ("bool", "positive limit switch closed"),
    "limit_neg": ("bool", "negative limit switch closed"),
    "tripped": ("bool", "firmware latched a limit-switch stop"),
    # ground truth of the plant
    "theta_true": ("rad", "motor angle"),
    "theta_dot_true": ("rad/s", "motor speed"),
    "beta_true": ("rad", "nozzle deflection"),
    "beta_dot_true": ("rad/s", "nozzle rate"),
    "i_true": ("A", "winding current"),
    "i_cmd": ("A", "drive current demand (speed-loop output)"),
    "i_target": ("A", "current the drive regulates (i_cmd + power-unit fault)"),
    "voltage": ("V", "drive output voltage"),
    "force": ("N", "actuator force (spring + damper of the compliant link)"),
    "stroke_true": ("m", "nozzle-side geometric stroke s(beta)"),
    "friction": ("N m", "EMA friction torque on the motor"),
    "d_motor": ("N m", "motor-side disturbance torque"),
    "d_nozzle": ("N m", "nozzle disturbance torque (operator, vehicle)"),
}
FAULT_UNITS = {"power_unit": "A", "i_ref": "A", "i_meas_1": "A", "i_meas_2": "A", "theta": "rad",
               "theta_dot_f": "rad/s", "beta": "rad", "y_a": "m"}
FIRMWARE_SIGNALS = ("i_ref", "i_meas_1", "i_meas_2", "theta", "theta_dot_f", "beta", "y_a",
                    "i_ref_raw", "i_meas_1_raw", "i_meas_2_raw", "counts", "theta_dot_raw", "beta_raw",
                    "y_a_raw", "limit_pos", "limit_neg")


def column_info(column: str) -> tuple:
    """``(SI unit, description)`` of a log column (``("", "")`` when the name is
    not one of the log's signals)."""
    if column == "time":
        return "s", "time since the start of the run"
    if column == "tick":
        return "bool", "the firmware stepped on this row (1 kHz); firmware values are held between"
    parts = column.split(".")
    if len(parts) == 3 and parts[1] == "fault":
        return (FAULT_UNITS.get(parts[2], ""),
                f"injected fault on {parts[2]}: faulty minus healthy reading (0 outside its window)")
    return SIGNALS.get(parts[-1], ("", ""))


def unit_of(column: str) -> str:
    """SI unit of a log column ("" when the name is not one of the log's signals)."""
    return column_info(column)[0]


def description_of(column: str) -> str:
    """What a log column holds, in words."""
    return column_info(column)[1]


#: the Parquet schema-metadata key of the log's format and ``meta`` (JSON)
PARQUET_KEY = b"tvcfdi.log"
SUFFIXES = (".parquet", ".npz", ".csv")


@dataclass
class SimLog:
    """Columns (1-D numpy arrays of equal length) plus run metadata."""

    columns: dict
    meta: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.columns[name]
        except KeyError:
            raise KeyError(f"no column {name!r}; see .keys()") from None

    def __contains__(self, name: str) -> bool:
        return name in self.columns

    def keys(self):
        return self.columns.keys()

    @property
    def time(self) -> np.ndarray:
        return self.columns["time"]

    @property
    def axes(self) -> tuple:
        return tuple(self.meta.get("axes", ("pitch", "yaw")))

    def __len__(self) -> int:
        return self.time.size

    def units(self) -> dict:
        return {c: unit_of(c) for c in self.columns}

    def fault_columns(self, axis: str | None = None) -> list:
        return [c for c in self.columns if ".fault." in c and (axis is None or c.startswith(axis + "."))]

    def firmware_view(self) -> dict:
        """The 1 kHz sample streams the firmware consumed (tick rows only):
        ``time`` plus ``<axis>.<signal>`` for :data:`FIRMWARE_SIGNALS` the log
        holds (a bench log, e.g. the SD card's, has the raw readings only) and
        the injected-fault ground truth."""
        sel = self.columns["tick"].astype(bool)
        out = {"time": self.time[sel]}
        for axis in self.axes:
            for s in FIRMWARE_SIGNALS:
                if f"{axis}.{s}" in self.columns:
                    out[f"{axis}.{s}"] = self.columns[f"{axis}.{s}"][sel]
        for c in self.fault_columns():
            out[c] = self.columns[c][sel]
        return out

    def firmware_matrix(self, axis: str, signals) -> np.ndarray:
        """Firmware-view streams of one axis as a float64 matrix (n_ticks, len(signals)),
        columns in the order given, e.g. ``["i_meas_1", "i_meas_2", "i_ref"]`` for a
        residual bank whose inputs are ordered ``[y; u]``."""
        fw = self.firmware_view()
        missing = [s for s in signals if f"{axis}.{s}" not in fw]
        if missing:
            raise KeyError(f"not in the firmware view: {missing}; available: {list(FIRMWARE_SIGNALS)}")
        return np.column_stack([np.asarray(fw[f"{axis}.{s}"], float) for s in signals])

    # -- files -----------------------------------------------------------------
    def save(self, path) -> Path:
        """Write ``.parquet`` (native: exact dtypes, unit and description of
        every column in the schema), ``.npz`` (exact) or ``.csv`` by the file
        suffix, through a temporary file renamed over ``path`` only when
        complete (an interrupted or failed save leaves the previous file as it was)."""
        path = Path(path)
        if path.suffix not in SUFFIXES:
            raise ValueError(f"unknown log format {path.suffix!r}: use {', '.join(SUFFIXES)}")
        return write_atomic(path, self._write)

    def _write(self, path):
        if path.suffix == ".parquet":
            _write_parquet(self, path)
        elif path.suffix == ".npz":
            np.savez_compressed(path, __meta__=np.array(json.dumps(self.meta)), **self.columns)
        else:
            names = list(self.columns)
            with open(path, "w", newline="") as fh:
                fh.write(f"# tvcfdi simulation log, format {FORMAT_VERSION}; meta: {json.dumps(self.meta)}\n")
                fh.write("# units: " + ",".join(unit_of(n) for n in names) + "\n")
                w = csv.writer(fh)
                w.writerow(names)
                data = np.column_stack([np.asarray(self.columns[n], float) for n in names])
                np.savetxt(fh, data, delimiter=",", fmt="%.9g")


def load_log(path) -> SimLog:
    """Read a log written by :meth:`SimLog.save` (``.parquet``, ``.npz`` or
    ``.csv``; a CSV may also be a plain table, its header on the first line
    that is not a ``#`` comment); :class:`~sim_harness.sim.errors.LogError`
    names the file and what is wrong, and where (line and column of a bad
    value, the field of a bad Parquet column, ...)."""
    path = Path(path)
    if path.suffix == ".npz":
        return _load_npz(path)
    if path.suffix == ".parquet":
        return _load_parquet(path)
    names, data, meta = read_csv_table(path)
    cols = {}
    for j, n in enumerate(names):
        v = data[:, j]
        unit = unit_of(n)
        cols[n] = v.astype(bool) if unit == "bool" else (v.astype(np.int64) if unit == "count" else v)
    return SimLog(cols, meta)


def read_csv_table(path):
    """``(names, data (rows, columns) float64, meta)`` of a CSV log: ``#``
    comment lines first (the simulator's two: meta, units), then the header
    line, then one numeric row per line. A bad value raises
    :class:`LogError` naming its line and column."""
    path = Path(path)
    meta, header_line = {}, 0
    try:
        with open(path, newline="") as fh:
            lines = fh.read().splitlines()
    except UnicodeDecodeError as exc:
        raise LogError(path, "<file>", f"not a text CSV log (byte {exc.start})") from None
    except IsADirectoryError:
        raise LogError(path, "<file>", "is a directory") from None
    except FileNotFoundError:
        raise LogError(path, "<file>", "no such file") from None
    while header_line < len(lines) and lines[header_line].startswith("#"):
        text = lines[header_line]
        if header_line == 0 and "meta: " in text:
            try:
                meta = json.loads(text.split("meta: ", 1)[1])
            except json.JSONDecodeError as exc:
                raise LogError(path, "line 1", f"meta is not JSON ({exc.msg})") from None
            if not isinstance(meta, dict):
                raise LogError(path, "line 1", "meta is not a JSON object")
        header_line += 1
    names = next(csv.reader([lines[header_line]]), []) if header_line < len(lines) else []
    names = [n.strip() for n in names]
    where = f"line {header_line + 1}"
    if not names or not any(names):
        raise LogError(path, where, "no column names (the header: the first line that is not a # comment)")
    empty = [j + 1 for j, n in enumerate(names) if not n]
    if empty:
        raise LogError(path, where, f"column {empty[0]} has no name")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise LogError(path, where, f"column {dup[0]!r} appears more than once")
    body = [(number, text) for number, text in enumerate(lines[header_line + 1:], header_line + 2)
            if text.strip() and not text.startswith("#")]
    if not body:
        raise LogError(path, "<data>", "no data rows after the header")
    try:
        data = np.loadtxt([text for _, text in body], delimiter=",", ndmin=2)
    except ValueError:
        data = None
    if data is None or data.shape[1] != len(names):
        for number, text in body:        # name the first bad line and column
            cells = next(csv.reader([text]))
            if len(cells) != len(names):
                raise LogError(path, f"line {number}", f"{len(cells)} values for {len(names)} columns")
            bad = [j for j, c in enumerate(cells) if not _is_float(c)]
            if bad:
                raise LogError(path, f"line {number}, column {names[bad[0]]}",
                               f"{cells[bad[0]]!r} is not a number")
        raise LogError(path, "<data>", "not numeric CSV rows")
    return names, data, meta


def _is_float(text):
    try:
        float(text)
    except ValueError:
        return False
    return True


def _write_parquet(log, path):
    import pyarrow as pa         # lazy: only a Parquet file needs it
    import pyarrow.parquet as pq

    fields, arrays = [], []
    for name, values in log.columns.items():
        arr = pa.array(np.asarray(values))
        fields.append(pa.field(name, arr.type, nullable=False,
                               metadata={"unit": unit_of(name), "description": description_of(name)}))
        arrays.append(arr)
    meta = json.dumps({"format": FORMAT_VERSION, "meta": log.meta})
    schema = pa.schema(fields, metadata={PARQUET_KEY: meta.encode()})
    pq.write_table(pa.Table.from_arrays(arrays, schema=schema), path, compression="zstd")


def _load_parquet(path) -> SimLog:
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except FileNotFoundError:
        raise LogError(path, "<file>", "no such file") from None
    except (pa.ArrowException, OSError) as exc:
        raise LogError(path, "<file>", f"not a readable Parquet file ({exc})") from None
    raw = (table.schema.metadata or {}).get(PARQUET_KEY)
    meta = {}
    if raw is not None:
        try:
            head = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise LogError(path, PARQUET_KEY.decode(), f"schema metadata is not JSON ({exc})") from None
        if not isinstance(head, dict) or not isinstance(head.get("meta", {}), dict):
            raise LogError(path, PARQUET_KEY.decode(), "schema metadata is not a JSON object with a 'meta' object")
        if head.get("format", FORMAT_VERSION) != FORMAT_VERSION:
            raise LogError(path, PARQUET_KEY.decode(), f"log format {head.get('format')!r}; this reader "
                                                         f"reads format {FORMAT_VERSION}")
        meta = head.get("meta", {})
    cols = {}
    for name, col in zip(table.column_names, table.columns):
        t = col.type
        if not (pa.types.is_floating(t) or pa.types.is_integer(t) or pa.types.is_boolean(t)):
            raise LogError(path, f"column {name}", f"type {t} is not numeric or boolean")
        if col.null_count:
            row = int(np.flatnonzero(np.asarray(col.is_null()))[0])
            raise LogError(path, f"column {name}, row {row}", "missing value (null)")
        cols[name] = col.to_numpy()
    if not cols or table.num_rows == 0:
        raise LogError(path, "<data>", "no columns or no rows")
    return SimLog(cols, meta)


def _load_npz(path) -> SimLog:
    try:
        with np.load(path, allow_pickle=False) as z:
            if "__meta__" not in z.files:
                raise LogError(path, "__meta__", "missing: not a log written by SimLog.save "
                                                 "(docs/log-format.md)")
            meta = json.loads(str(z["__meta__"]))
            cols = {k: z[k] for k in z.files if k != "__meta__"}
    except LogError:
        raise
    except (EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise LogError(path, "<file>", f"empty, truncated or not an npz archive ({exc})") from None
    except json.JSONDecodeError as exc:
        raise LogError(path, "__meta__", f"not JSON ({exc.msg})") from None
    except ValueError as exc:   # numpy: object arrays, bad headers
        raise LogError(path, "<file>", str(exc)) from None
    if not isinstance(meta, dict):
        raise LogError(path, "__meta__", "not a JSON object")
    return SimLog(cols, meta)
