"""Digital filters of the Teensy signal chain (1 kHz).

Biquad low-pass by the bilinear transform with pre-warping at ``fc``:
``H(s) = wc^2 / (s^2 + (wc/q) s + wc^2)`` -> ``(b, a)`` with ``a[0] = 1``
(scipy sign convention; :func:`cmsis_coefficients` flips ``a1, a2`` for the
CMSIS-DSP layout ``y = b0 x + b1 x1 + b2 x2 + a1 y1 + a2 y2``).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter


def lowpass_biquad(fc_hz: float, q: float, fs_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Second-order low-pass, unit DC gain (RBJ cookbook form of the pre-warped bilinear map)."""
    w0 = 2 * math.pi * fc_hz / fs_hz
    alpha = math.sin(w0) / (2 * q)
    c = math.cos(w0)
    a0 = 1 + alpha
    b = np.array([(1 - c) / 2, 1 - c, (1 - c) / 2]) / a0
    a = np.array([1.0, -2 * c / a0, (1 - alpha) / a0])
    return b, a


def cmsis_coefficients(b: np.ndarray, a: np.ndarray) -> tuple[float, float, float, float, float]:
    """``(b0, b1, b2, a1, a2)`` in the CMSIS-DSP sign convention."""
    return float(b[0]), float(b[1]), float(b[2]), float(-a[1]), float(-a[2])


def apply(b: np.ndarray, a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Run the filter from zero state along axis 0."""
    return lfilter(b, a, x, axis=0)


def backward_difference(x: np.ndarray, Ts: float) -> np.ndarray:
    """``(x[k] - x[k-1]) / Ts`` with ``x[-1] = x[0]`` (zero at the first sample)."""
    d = np.zeros_like(x, dtype=float)
    d[1:] = np.diff(x, axis=0) / Ts
    return d
