"""The PC side of the sketch's virtual-fault port (docs/sketch.md, "Fault
port"): ASCII command lines with an NMEA-style checksum, the replies, and a
scenario's faults as timed commands (the bench PC of the paper's Section
6.1.2 sends them while the experiment runs).

    line = text "*" HH "\\r\\n",  HH = XOR of the bytes of text, two hex digits

Commands: ``BIAS|DRIFT|SCALE <axis> <channel> <value>``, ``STUCK <axis>
<channel>``, ``CLEAR [<axis> <channel>]``, ``STATUS``; replies ``OK <seq>
<active>`` (seq: the first SD record the command is in force on) or ``ERR
<reason>``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

#: scenario fault type -> command of the fault port (the others need the PC to send updates)
COMMANDS = {"bias": "BIAS", "drift": "DRIFT", "scale": "SCALE", "stuck": "STUCK"}


def checksum(text):
    """Two hex digits of the XOR of the bytes of ``text``."""
    x = 0
    for b in text.encode("ascii"):
        x ^= b
    return f"{x:02X}"


def command_line(text):
    """``text`` as one line of the port: ``text*HH\\r\\n`` (bytes)."""
    if "*" in text or "\n" in text or "\r" in text:
        raise ValueError(f"command {text!r}: '*' and line ends are not allowed in a command")
    return f"{text}*{checksum(text)}\r\n".encode("ascii")


@dataclass(frozen=True)
class Reply:
    ok: bool
    seq: int | None
    active: int | None
    text: str


def parse_reply(line):
    """A reply line (bytes or str, with its checksum) -> :class:`Reply`;
    ValueError for a line whose checksum is wrong or missing."""
    line = line.decode("ascii", errors="replace") if isinstance(line, bytes) else line
    line = line.strip()
    text, star, hh = line.rpartition("*")
    if not star or checksum(text) != hh.upper():
        raise ValueError(f"reply {line!r}: checksum missing or wrong")
    words = text.split()
    if words[:1] == ["OK"] and len(words) == 3:
        return Reply(True, int(words[1]), int(words[2]), text)
    return Reply(False, None, None, text)


def scenario_commands(scenario):
    """``[(time s, command text)]`` of a scenario's faults (``fault.type`` bias,
    drift, scale, stuck; SI values), with a ``CLEAR`` at each fault's
    ``stop_s``. A type the port does not hold (noise, intermittent) raises
    ValueError naming the fault."""
    out = []
    for f in scenario.faults:
        if f.type not in COMMANDS:
            raise ValueError(f"fault {f.label or f.signal} ({f.type}): the fault port takes "
                             f"{', '.join(COMMANDS)}; send {f.type} faults as a series of BIAS commands")
        if f.type == "stuck" and f.value is not None:
            raise ValueError(f"fault {f.label or f.signal}: stuck at a given value; the port holds the last "
                             "reading (STUCK) only")
        value = {"bias": f.magnitude, "drift": f.rate, "scale": f.factor}.get(f.type)
        args = [COMMANDS[f.type], f.axis, f.signal] + ([repr(float(value))] if value is not None else [])
        out.append((float(f.start_s), " ".join(args)))
        if math.isfinite(f.stop_s):
            out.append((float(f.stop_s), f"CLEAR {f.axis} {f.signal}"))
    return sorted(out, key=lambda c: c[0])


class FaultPort:
    """The fault port on a serial port (pyserial URL or path)."""

    def __init__(self, port, baudrate=115200, timeout=1.0):
        import serial
        self.ser = serial.serial_for_url(port, baudrate=baudrate, timeout=timeout)

    def send(self, text):
        """Send one command; its :class:`Reply`."""
        self.ser.write(command_line(text))
        line = self.ser.readline()
        if not line:
            raise TimeoutError(f"no reply to {text!r} within {self.ser.timeout} s")
        return parse_reply(line)

    def play(self, commands, start=None):
        """Send ``[(t s, text)]`` at their times from ``start`` (default now); the replies."""
        start = time.monotonic() if start is None else start
        replies = []
        for t, text in commands:
            time.sleep(max(0.0, start + t - time.monotonic()))
            replies.append(self.send(text))
        return replies

    def close(self):
        self.ser.close()
