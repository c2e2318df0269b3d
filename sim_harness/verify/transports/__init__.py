"""Transports between the harness and the generated FDI: ``direct`` (ctypes
calls), ``can`` (python-can, CAN FD or classic), ``serial`` (pyserial, to a
host tty program, a real port, or the emulated Cortex-M7 under QEMU).
Frames: docs/frames.md; the target: docs/target.md.
"""
from sim_harness.verify.transports.codec import CanCodec, FrameStats, SequenceCheck, SerialCodec, SerialStream
from sim_harness.verify.transports.links import (CanTransport, DirectTransport, SerialTransport, TransportRun,
                                                 open_transport)

__all__ = ["CanCodec", "FrameStats", "SequenceCheck", "SerialCodec", "SerialStream", "CanTransport",
           "DirectTransport", "SerialTransport", "TransportRun", "open_transport"]
