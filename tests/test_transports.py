"""Residuals and status words over CAN (FD and classic) and serial (pty to a
host process) are bit-identical to the direct host call and the float32
reference, on the sine experiment with the Section 6.3 faults."""
import numpy as np
import pytest
from test_transport_cases import sine_with_faults

from sim_harness.verify.transports.verify import verify_inputs


@pytest.fixture(scope="module")
def inputs():
    return sine_with_faults(5.0)


@pytest.mark.parametrize("transport, options", [("can", {}), ("serial", {})])
def test_bit_identical_through_transport(inputs, transport, options):
    v = verify_inputs(inputs, transport, **options)
    assert v.bit_exact, v.report()
    assert v.run.harness["samples"] == inputs.shape[0]
    assert v.run.harness["rx_ok"] == v.run.harness["tx_frames"]
    assert not v.run.harness.rejected and not v.run.device.rejected
    assert v.run.harness["rx_lost"] == 0 and v.run.device["samples"] == inputs.shape[0]
    # the faults reach the status words: the state field changes during the run
    assert len(np.unique(v.run.status[:, 0] & 0x7)) > 1


def test_classic_can_bit_identical(inputs):
    v = verify_inputs(inputs[:800], "can", fd=False)
    assert v.bit_exact, v.report()
    # the device also took the control messages: the reset and the final stats request
    # + the reset (taken: 1 after the counters restart) and the stats request (3 segments)
    assert v.run.device["rx_ok"] == 800 * 2 * 6 + 4 and v.run.harness["rx_ok"] == 800 * 2 * 7


@pytest.mark.parametrize("fd", [True, False])
def test_can_reset_over_the_bus_restarts_a_device_with_history(inputs, fd):
    """Two runs on one CAN device, nothing but frames between: the control
    message's reset makes the second run start from the initial FDI state
    (bit-exact again), and the stats messages report the device's counters."""
    from codegen.config import load_config
    from codegen.apps.fly_safe import fly_safe_design
    from sim_harness.verify.reference import run_float32
    from sim_harness.verify.transports.links import CanTransport
    x = inputs[:300]
    ref = run_float32(fly_safe_design(load_config()), x)
    t = CanTransport(load_config().frames, fd=fd)
    try:
        for _ in range(2):
            run = t.run(x)
            assert np.array_equal(run.residuals.view(np.uint32), ref.residuals.view(np.uint32))
            assert np.array_equal(run.status, ref.status)
            per_sample = 2 if fd else 2 * 6
            assert run.device["samples"] == 300 and run.device["rx_ok"] == 300 * per_sample + (2 if fd else 4)
            assert not run.device.rejected
        over_bus = t.device_stats().counts
        direct = t.device.node.stats().counts       # read by ctypes: now also the reply's frames
        assert direct["tx_frames"] == over_bus["tx_frames"] + len(over_bus)
        assert {k: v for k, v in direct.items() if k != "tx_frames"} == \
               {k: v for k, v in over_bus.items() if k != "tx_frames"}
    finally:
        t.close()


def test_direct_matches_reference(inputs):
    assert verify_inputs(inputs, "direct").bit_exact


def test_cli_verify_prints_result_and_statistics(capsys):
    from tvcfdi.main import main
    assert main(["verify", "--transport", "serial", "--experiment", "step", "--duration", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "EQUIVALENT" in out and "device frames:  sent" in out
