"""The generated FDI and frame codec on the emulated Cortex-M7
(qemu-system-arm -M mps2-an500), over its UART, against the same harness."""
import shutil

import numpy as np
import pytest
from test_transport_cases import sine_with_faults

from codegen.config import load_config
from sim_harness.verify.transports import SerialTransport
from sim_harness.verify.transports.node_build import m7_elf, m7_size
from sim_harness.verify.transports.verify import verify_inputs

pytestmark = pytest.mark.skipif(shutil.which("qemu-system-arm") is None or
                                shutil.which("arm-none-eabi-gcc") is None,
                                reason="needs qemu-system-arm and gcc-arm-none-eabi (.ci/run installs them)")


@pytest.mark.parametrize("lanes", [1, 2, 4])
def test_echo_firmware_loops_frames_back(lanes):
    """One UART (a real port's case) or several in parallel (the default, 4)."""
    x = np.random.default_rng(5).normal(size=(200, 12)).astype(np.float32)
    t = SerialTransport(load_config().frames, target="m7", model="echo", lanes=lanes)
    try:
        run = t.run(x)
    finally:
        t.close()
    assert run.received.all() and run.device["samples"] == 200
    assert [d["samples"] for d in run.device_lanes] == [200 // lanes] * lanes
    assert all(not d.rejected and d["rx_lost"] == 0 for d in run.device_lanes)
    assert run.residuals[:, :5].view(np.uint32).tolist() == x[:, :5].view(np.uint32).tolist()


def test_m7_bit_identical_on_sine_with_section_6_3_faults():
    x = sine_with_faults(5.0)
    v = verify_inputs(x, "serial", target="m7")
    assert v.bit_exact, v.report()
    assert v.run.device["samples"] == x.shape[0] and not v.run.device.rejected
    assert len(np.unique(v.run.status[:, 0] & 0x7)) > 1


def test_m7_elf_sizes():
    size = m7_size(m7_elf("fdi"))
    assert 0 < size["text"] < 64 * 1024 and size["data"] < 1024
