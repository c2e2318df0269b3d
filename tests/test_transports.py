"""Residuals and status words over CAN (FD and classic) and serial (pty to a
host process) are bit-identical to the direct host call and the float32
reference, on the sine experiment with the Section 6.3 faults."""
import numpy as np
import pytest

from test_transport_cases import sine_with_faults
from sim_harness.transports.verify import verify_inputs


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
    assert v.run.device["rx_ok"] == 800 * 2 * 6 and v.run.harness["rx_ok"] == 800 * 2 * 7


def test_direct_matches_reference(inputs):
    assert verify_inputs(inputs, "direct").bit_exact


def test_cli_verify_prints_result_and_statistics(capsys):
    from codegen.cli import main
    assert main(["verify", "--transport", "serial", "--experiment", "step", "--duration", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "EQUIVALENT" in out and "device frames:  sent" in out
