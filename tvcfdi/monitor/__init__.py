"""tvcfdi monitor: a live view of the FDI target in the browser (residuals
over their thresholds, status words, frame counters) that records to
Parquet as it runs (docs/monitor.md):

    tvcfdi monitor --serial PORT                  a board in bench mode (its telemetry)
    tvcfdi monitor --can CHANNEL [--can-interface socketcan]   FDI messages on a bus
    tvcfdi monitor --serial PORT --feed sine --scenario S      drive a board in link mode
    tvcfdi monitor --target host|m7 --feed sine --scenario S   the host node / emulated M7

With --feed the monitor is the harness: it simulates the experiment on the
bench twin and sends it to the target at the bench's rate (--speed), from
when the first page opens (--no-wait: at once).
The page is served on loopback; the URL is printed on stdout.
"""
from tvcfdi.monitor.cli import add_arguments, cmd_monitor

__all__ = ["add_arguments", "cmd_monitor"]
