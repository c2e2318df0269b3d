"""The monitor's recording: Parquet (pyarrow), the column names of the
simulation log (:mod:`sim_harness.sim.log`; docs/log-format.md) plus the
FDI's outputs, units and descriptions in the schema metadata
(docs/monitor.md), written row group by row group while the monitor runs.

Columns: ``time`` (s), ``tick`` (bool, every row is an FDI step), ``seq``
(the link's frame sequence of the sample, or the sample index),
``<axis>.<reading>`` (the readings the FDI stepped on, by their log column:
``pitch.i_meas_1_raw``, ``pitch.theta``, ...), ``<axis>.<residual>``
(float32 as received), ``<axis>.status_<bank>`` (uint32 status words,
docs/c-api.md). Field metadata: ``unit``, ``description``; schema
metadata ``tvcfdi``: JSON of the run (config name, digest, axes, sample
period, source).
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from sim_harness.sim.errors import LogError
from sim_harness.sim.log import SimLog

ROW_GROUP = 2000


def columns(design, log_columns, units):
    """``[(name, arrow type, unit, description)]`` of a design's recording;
    ``log_columns`` {raw reading: log column}, ``units`` {signal: (unit, description)}."""
    cols = [("time", pa.float64(), "s", "time of the sample"),
            ("tick", pa.bool_(), "bool", "an FDI step (every row)"),
            ("seq", pa.int64(), "", "link frame sequence of the sample (unwrapped), or the sample index")]
    for a, name in design.raw_inputs:
        unit, what = units.get(name, ("", ""))
        cols.append((f"{a}.{log_columns.get(name, name)}", pa.float32(), unit, f"{what} (FDI input {name})".strip()))
    for ax in design.axes:
        for b in ax.banks:
            for sec, unit in zip(b.sections, b.units or ("",) * len(b.sections)):
                cols.append((f"{ax.name}.{sec.name}", pa.float32(), unit, f"residual of bank {b.name}"))
    for a, b in design.banks:
        cols.append((f"{a}.status_{b}", pa.uint32(), "", f"status word of bank {b} (docs/c-api.md)"))
    return cols


class Recorder:
    """Appends samples to a Parquet file; :meth:`close` writes its footer
    (the file is readable from then on)."""

    def __init__(self, path, cols, meta):
        self.path = Path(path)
        self.cols = cols
        fields = [pa.field(n, t, metadata={"unit": u, "description": d}) for n, t, u, d in cols]
        self.schema = pa.schema(fields, metadata={"tvcfdi": json.dumps(meta)})
        self.tmp = self.path.with_name(f".{self.path.name}.part-{os.getpid()}")
        self.writer = pq.ParquetWriter(self.tmp, self.schema)
        self.rows = []
        self.count = 0

    def add(self, row):
        """``row``: one value per column, in order."""
        self.rows.append(row)
        if len(self.rows) >= ROW_GROUP:
            self.flush()

    def flush(self):
        if not self.rows:
            return
        data = list(zip(*self.rows))
        arrays = [pa.array(np.asarray(v), type=t) for v, (_, t, _, _) in zip(data, self.cols)]
        self.writer.write_table(pa.Table.from_arrays(arrays, schema=self.schema))
        self.count += len(self.rows)
        self.rows = []

    def close(self):
        """Flush, write the footer and move the file into place."""
        if self.writer is None:
            return self.path
        self.flush()
        self.writer.close()
        self.writer = None
        os.replace(self.tmp, self.path)
        return self.path


def load_recording(path) -> SimLog:
    """A monitor recording as a :class:`~sim_harness.sim.log.SimLog`."""
    path = Path(path)
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowInvalid) as exc:
        raise LogError(path, "<file>", f"not a readable Parquet file ({exc})") from None
    meta = table.schema.metadata or {}
    if b"tvcfdi" not in meta:
        raise LogError(path, "schema metadata", "no 'tvcfdi' entry: not a monitor recording (docs/monitor.md)")
    cols = {n: table.column(n).to_numpy() for n in table.column_names}
    return SimLog(cols, json.loads(meta[b"tvcfdi"]))
