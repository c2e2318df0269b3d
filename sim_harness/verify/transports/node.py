"""ctypes handle on the FDI node library (``libtvcfdi_node.so``): feed it
serial bytes or CAN frames, read its replies and frame statistics."""
from __future__ import annotations

import ctypes

import numpy as np

from codegen.config.frames import STAT_NAMES
from sim_harness.verify.transports.node_build import host_library
from sim_harness.verify.transports.codec import FrameStats


class _CanFrame(ctypes.Structure):
    _fields_ = [("id", ctypes.c_uint32), ("len", ctypes.c_uint32), ("data", ctypes.c_uint8 * 64)]


class NodeLibrary:
    """One node (its own state) in a host build; ``model`` "fdi" or "echo"."""

    def __init__(self, spec, model="fdi", path=None, key_file=None):
        self.spec = spec
        self.lib = ctypes.CDLL(str(path or host_library(model, key_file=key_file)))
        lib = self.lib
        lib.tf_node_size.restype = ctypes.c_uint32
        lib.tf_node_serial_byte.restype = ctypes.c_uint32
        lib.tf_node_serial_byte.argtypes = [ctypes.c_void_p, ctypes.c_uint8, ctypes.c_void_p, ctypes.c_uint32]
        lib.tf_node_can_frame.restype = ctypes.c_uint32
        lib.tf_node_can_frame.argtypes = [ctypes.c_void_p, ctypes.c_uint32, ctypes.c_char_p, ctypes.c_uint32,
                                          ctypes.c_void_p]
        lib.tf_node_stats.restype = ctypes.POINTER(ctypes.c_uint32)
        lib.tf_node_stats.argtypes = [ctypes.c_void_p]
        lib.tf_node_step.argtypes = [ctypes.c_void_p] * 4
        lib.tf_node_lane_ready.restype = ctypes.c_int
        lib.tf_node_lane_ready.argtypes = [ctypes.c_void_p, ctypes.c_uint32]
        lib.tf_node_lane_byte.argtypes = [ctypes.c_void_p, ctypes.c_uint32, ctypes.c_uint8]
        lib.tf_node_lane_take.restype = ctypes.c_int
        lib.tf_node_lane_take.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint32), ctypes.c_void_p,
                                          ctypes.c_uint32, ctypes.POINTER(ctypes.c_uint32)]
        lib.tf_node_lane_stats.restype = ctypes.POINTER(ctypes.c_uint32)
        lib.tf_node_lane_stats.argtypes = [ctypes.c_void_p, ctypes.c_uint32]
        self.state = ctypes.create_string_buffer(int(lib.tf_node_size()))
        self.tx = (ctypes.c_uint8 * 512)()
        self.out = (_CanFrame * max(spec.n_axes * len(spec.output_values), len(STAT_NAMES)))()   # TF_MAX_CAN_OUT
        self.reset()

    def reset(self):
        self.lib.tf_node_init(self.state)

    def serial_bytes(self, data):
        """Feed bytes; returns every byte the node sends back."""
        out = bytearray()
        for b in bytes(data):
            n = self.lib.tf_node_serial_byte(self.state, b, self.tx, len(self.tx))
            out += bytes(self.tx[:n])
        return bytes(out)

    def lane_bytes(self, data):
        """Lanes as the firmware drives them: ``data`` {lane: bytes}; each round
        feeds one byte of every lane the node will read, then takes every frame
        in order. Returns ([(lane, reply bytes)], {lane: bytes left unread})."""
        lib, left, out = self.lib, {k: bytes(v) for k, v in data.items()}, []
        lane, n = ctypes.c_uint32(), ctypes.c_uint32()
        while True:
            fed = False
            for k in sorted(left):
                if left[k] and lib.tf_node_lane_ready(self.state, k):
                    lib.tf_node_lane_byte(self.state, k, left[k][0])
                    left[k], fed = left[k][1:], True
            while lib.tf_node_lane_take(self.state, ctypes.byref(lane), self.tx, len(self.tx), ctypes.byref(n)):
                if n.value:
                    out.append((lane.value, bytes(self.tx[:n.value])))
            if not fed:
                return out, {k: v for k, v in left.items() if v}

    def lane_stats(self, lane):
        p = self.lib.tf_node_lane_stats(self.state, lane)
        return FrameStats({k: int(p[i]) for i, k in enumerate(STAT_NAMES)})

    def can_frame(self, frame_id, data):
        """Feed one CAN frame; returns [(id, data)] sent back."""
        data = bytes(data)
        n = self.lib.tf_node_can_frame(self.state, frame_id, data, len(data), self.out)
        return [(self.out[i].id, bytes(self.out[i].data[:self.out[i].len])) for i in range(n)]

    def step(self, raw):
        """The model's step on one sample (all axes): (residuals, status)."""
        s = self.spec
        x = np.ascontiguousarray(raw, np.float32)
        res = np.empty(s.n_axes * len(s.residuals), np.float32)
        status = np.empty(s.n_axes * len(s.banks), np.uint32)
        self.lib.tf_node_step(self.state, x.ctypes.data, res.ctypes.data, status.ctypes.data)
        return res, status

    def stats(self):
        p = self.lib.tf_node_stats(self.state)
        return FrameStats({k: int(p[i]) for i, k in enumerate(STAT_NAMES)})
