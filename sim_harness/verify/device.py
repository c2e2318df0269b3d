"""ctypes loader of the generated FDI's host shared library
(``lib<prefix>.so`` built by ``make`` or ``generate-firmware``).

The library is driven through its batch entry point; the layout constants
are taken from the design it was generated from and checked against the
library (state size, schema version, digest), so a stale library fails
loudly instead of computing with the wrong coefficients.
"""
from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from sim_harness.verify.reference import ReferenceRun


class DeviceError(RuntimeError):
    """The library does not match the design, or cannot be loaded."""


class _Header(ctypes.Structure):
    _fields_ = [("schema_version", ctypes.c_uint32), ("sample_time_s", ctypes.c_float),
                ("digest", ctypes.c_char * 65)]


def _ptr(ctype):
    return np.ctypeslib.ndpointer(dtype=ctype, flags="C_CONTIGUOUS")


class FirmwareLibrary:
    """The generated FDI of ``design`` in ``path`` (a shared library)."""

    def __init__(self, path, design, prefix=None):
        self.path = Path(path)
        self.design = design
        self.prefix = prefix or f"fdi_{design.name}"
        try:
            self.lib = ctypes.CDLL(str(self.path))
        except OSError as exc:
            raise DeviceError(f"cannot load {self.path}: {exc}") from None
        p = self.prefix
        self._batch = getattr(self.lib, f"{p}_batch")
        self._batch.restype = None
        self._init = getattr(self.lib, f"{p}_init")
        self._init.restype = None
        size = getattr(self.lib, f"{p}_state_size")
        size.restype = ctypes.c_uint32
        self.state_size = int(size())
        header = _Header.in_dll(self.lib, f"{p}_coefficients")
        if header.schema_version != design.schema_version:
            raise DeviceError(f"{self.path}: schema {header.schema_version}, design {design.schema_version}")
        if header.digest.decode() != design.digest:
            raise DeviceError(f"{self.path}: digest {header.digest.decode()[:16]}... does not match the "
                              f"design's {design.digest[:16]}...: rebuild the library")
        self.state = ctypes.create_string_buffer(self.state_size)
        self.reset()

    @property
    def digest(self):
        return _Header.in_dll(self.lib, f"{self.prefix}_coefficients").digest.decode()

    def reset(self):
        """``<prefix>_init`` on the library's state."""
        self._init(self.state)

    def run(self, inputs, signals=True, reset=True, thresholds=False):
        """Residuals, status words and (optionally) chain signals for ``inputs``
        ``(n, n_raw)`` (cast to float32), as a :class:`ReferenceRun`; with
        ``thresholds`` also the ``(n, n_residuals)`` float32 threshold each
        residual was compared with (adaptive ones as computed by the C)."""
        d = self.design
        x = np.ascontiguousarray(inputs, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] != len(d.raw_inputs):
            raise ValueError(f"inputs must be (n, {len(d.raw_inputs)})")
        n = x.shape[0]
        res = np.empty((n, len(d.residuals)), np.float32)
        status = np.empty((n, len(d.banks)), np.uint32)
        sig = np.empty((n, len(d.signals)), np.float32) if signals else None
        thr = np.empty((n, len(d.residuals)), np.float32) if thresholds else None
        if reset:
            self.reset()
        optional = lambda a: _ptr(np.float32) if a is not None else ctypes.c_void_p  # noqa: E731
        self._batch.argtypes = [ctypes.c_void_p, _ptr(np.float32), ctypes.c_uint32, _ptr(np.float32),
                                _ptr(np.uint32), optional(sig), optional(thr)]
        self._batch(self.state, x, n, res, status, sig, thr)
        return ReferenceRun(res, status, sig, thr)
