"""Transports between the harness and the generated FDI: ``direct`` (ctypes
calls), ``can`` (python-can, CAN FD or classic), ``serial`` (pyserial, to a
host tty program, a real port, or the emulated Cortex-M7 under QEMU).
Frames: docs/frames.md; the target: docs/target.md.

The names below are imported on first use (PEP 562), so that running a
submodule as a program (``python3 -m sim_harness.verify.transports.auth``)
does not import it twice.
"""
import importlib

_WHERE = {"CanCodec": "codec", "FrameStats": "codec", "SequenceCheck": "codec", "SerialCodec": "codec",
          "SerialStream": "codec", "CanTransport": "links", "DirectTransport": "links",
          "SerialTransport": "links", "TransportRun": "links", "open_transport": "links"}

__all__ = list(_WHERE)


def __getattr__(name):
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
