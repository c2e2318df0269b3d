"""The simulation log: named columns at the log rate, CSV and NPZ files,
and the 1 kHz firmware view.  The format is documented in docs/log-format.md.

Columns are ``time``, ``tick`` and ``<axis>.<signal>``; injected faults are
``<axis>.fault.<signal>`` (the deviation added to that reading).  Firmware
values update on tick rows (``tick == 1``) and are held on the rows between.
"""
from __future__ import annotations

import csv
import json
import os
import warnings
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import LogError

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


def unit_of(column: str) -> str:
    if column == "time":
        return "s"
    if column == "tick":
        return "bool"
    parts = column.split(".")
    if len(parts) == 3 and parts[1] == "fault":
        return FAULT_UNITS.get(parts[2], "")
    return SIGNALS.get(parts[-1], ("",))[0]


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
        """Write ``.npz`` (compact, exact) or ``.csv`` by the file suffix,
        through a temporary file renamed over ``path`` only when complete (an
        interrupted or failed save leaves the previous file as it was)."""
        path = Path(path)
        if path.suffix not in (".npz", ".csv"):
            raise ValueError(f"unknown log format {path.suffix!r}: use .npz or .csv")
        tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
        try:
            self._write(tmp)
            os.replace(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return path

    def _write(self, path):
        if path.suffix == ".npz":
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
    """Read a log written by :meth:`SimLog.save` (``.npz`` or ``.csv``);
    :class:`~sim_harness.sim.errors.LogError` names the file and what is wrong
    (not a zip archive, truncated, no ``__meta__``, no data rows, ...)."""
    path = Path(path)
    if path.suffix == ".npz":
        return _load_npz(path)
    try:
        with open(path) as fh:
            first = fh.readline()
            meta = json.loads(first.split("meta: ", 1)[1]) if "meta: " in first else {}
            fh.readline()
            names = next(csv.reader([fh.readline()]), [])
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)    # "input contained no data": refused below
                data = np.loadtxt(fh, delimiter=",", ndmin=2)
    except UnicodeDecodeError as exc:
        raise LogError(path, "<file>", f"not a text CSV log (byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise LogError(path, "line 1", f"meta is not JSON ({exc.msg})") from None
    except ValueError as exc:
        raise LogError(path, "<data>", f"not numeric CSV rows ({exc})") from None
    if not names:
        raise LogError(path, "line 3", "no column names (a log has two comment lines, then the header)")
    if data.shape[0] == 0:
        raise LogError(path, "<data>", "no data rows after the header")
    if data.shape[1] != len(names):
        raise LogError(path, "<data>", f"{data.shape[1]} values per row for {len(names)} columns")
    cols = {}
    for j, n in enumerate(names):
        v = data[:, j]
        unit = unit_of(n)
        cols[n] = v.astype(bool) if unit == "bool" else (v.astype(np.int64) if unit == "count" else v)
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
