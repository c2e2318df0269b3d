"""Build and bind the compiled plant kernel (``kernel.c``).

The kernel is compiled with the system C compiler (``$CC``, default ``gcc``)
on first use and cached in the user's private build cache
(:mod:`sim_harness.sim.cache`: ``$TVCFDI_CACHE``, default ``~/.cache/tvcfdi``,
0700, checked before anything is loaded from it), keyed by a hash of the
source and flags, so a fresh machine or CI builds it automatically.  Layouts (parameter, state, output
names) are read from the library itself, never duplicated here.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
from functools import lru_cache
from pathlib import Path

import numpy as np

from sim_harness.sim.cache import cache_dir, publish, staging_dir, verified

SOURCE = Path(__file__).with_name("kernel.c")
CFLAGS = ["-O3", "-std=c99", "-fPIC", "-shared", "-fno-math-errno", "-ffp-contract=off", "-Wall", "-Wextra"]
N_AXES = 2

_dptr = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")


class KernelBuildError(RuntimeError):
    """The C kernel could not be compiled (no compiler, or a compile error)."""


def build(force: bool = False) -> Path:
    """Compile ``kernel.c`` into a shared library if not cached; return its path
    (checked: private to this user and the bytes that were built)."""
    cc = os.environ.get("CC", "gcc")
    try:
        src = SOURCE.read_bytes()
    except FileNotFoundError:
        raise KernelBuildError(f"{SOURCE} is missing: install sim_harness with its kernel.c (package data)") from None
    digest = hashlib.sha256(src + " ".join([cc] + CFLAGS).encode()).hexdigest()[:16]
    cache = cache_dir()
    lib = cache / f"sim_kernel-{digest}" / "tvcfdi_sim_kernel.so"
    if not force and verified(lib):
        return lib
    if shutil.which(cc) is None:
        raise KernelBuildError(f"C compiler {cc!r} not found; install gcc (apt-get install gcc)")
    stage = staging_dir(cache, lib.parent.name)
    cmd = [cc, *CFLAGS, str(SOURCE), "-o", str(stage / lib.name), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        shutil.rmtree(stage, ignore_errors=True)
        raise KernelBuildError(f"compiling {SOURCE} failed:\n{' '.join(cmd)}\n{res.stderr}")
    if force and lib.parent.exists():
        shutil.rmtree(lib.parent)
    publish(stage, lib)
    return verified(lib)


def _names(fn) -> tuple[str, ...]:
    fn.restype = ctypes.c_char_p
    return tuple(n for n in fn().decode().split(",") if n)


class Kernel:
    """ctypes binding of the plant kernel with its named layouts."""

    def __init__(self, path: Path):
        self.lib = ctypes.CDLL(str(path))
        lib = self.lib
        self.axis_params = _names(lib.sim_axis_param_names)
        self.global_params = _names(lib.sim_global_param_names)
        self.cont_states = _names(lib.sim_cont_state_names)
        self.disc_states = _names(lib.sim_disc_state_names)
        self.outputs = _names(lib.sim_output_names)
        self.dist_inputs = _names(lib.sim_dist_input_names)
        self.fault_channels = _names(lib.sim_fault_channel_names)
        lib.sim_input_width.restype = ctypes.c_int
        self.input_width = lib.sim_input_width()
        lib.sim_run.restype = ctypes.c_int
        lib.sim_run.argtypes = [_dptr, _dptr, ctypes.c_long, _dptr, _dptr, _dptr, _dptr, _dptr, _dptr,
                                ctypes.c_long, ctypes.c_long]
        lib.sim_derivative.restype = None
        lib.sim_derivative.argtypes = [_dptr, _dptr, _dptr, _dptr, _dptr, _dptr]
        lib.sim_geometry.restype = None
        lib.sim_geometry.argtypes = [_dptr, _dptr, ctypes.c_long, _dptr, _dptr, _dptr]

    # -- packing -----------------------------------------------------------
    def pack_axis_params(self, per_axis: list[dict]) -> np.ndarray:
        """(N_AXES, NP) array from one name->value dict per axis."""
        return np.array([[float(d[n]) for n in self.axis_params] for d in per_axis])

    def pack_global_params(self, values: dict) -> np.ndarray:
        return np.array([float(values[n]) for n in self.global_params])

    # -- calls ---------------------------------------------------------------
    def run(self, P, G, cmd, dist, faults, xc, xd, out, row0: int = 0) -> None:
        """Advance ``cmd.shape[0]`` ticks in place, writing rows from ``row0`` of
        ``out`` (n_axes, n_outputs, n_rows); see ``sim_run`` in kernel.c."""
        rc = self.lib.sim_run(P, G, cmd.shape[0], cmd, dist, faults, xc, xd, out, row0, out.shape[-1])
        if rc != 0:
            raise FloatingPointError("plant state became non-finite: integration diverged")

    def derivative(self, P, G, x, u):
        """State derivative and aux outputs (i_cmd, i_target, voltage, force, stroke, friction)."""
        dx = np.empty(N_AXES * len(self.cont_states))
        aux = np.empty(N_AXES * 6)
        self.lib.sim_derivative(P, G, np.ascontiguousarray(x, float), np.ascontiguousarray(u, float), dx, aux)
        return dx, aux.reshape(N_AXES, 6)

    def geometry(self, P, G, beta):
        """Strokes s (n, 2) in m and Jacobians ds/dbeta (n, 2, 2) in m/rad for beta (n, 2) in rad."""
        beta = np.ascontiguousarray(np.atleast_2d(beta), float)
        n = beta.shape[0]
        s = np.empty((n, N_AXES))
        J = np.empty((n, N_AXES, N_AXES))
        self.lib.sim_geometry(P, G, n, beta, s, J)
        return s, J


@lru_cache(maxsize=1)
def load() -> Kernel:
    """The process-wide kernel, built on first use."""
    return Kernel(build())
