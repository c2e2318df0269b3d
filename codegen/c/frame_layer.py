"""The files made from the frame specification (``[frames]``,
:class:`codegen.config.frames.FrameSpec`): the DBC database and the C frame
codec and node; and the check that the frames carry the generated FDI's
values. Layouts are in docs/frames.md.
"""
from __future__ import annotations

from pathlib import Path

import jinja2

from codegen.config import ConfigError
from codegen.config.frames import (ANSWER_WORDS, CAN_ANSWER_INDEX, CAN_COMMANDS, CAN_HEADER, CAN_KINDS,
                                   CAN_SECURED_DATA, CAN_SECURED_KINDS, CAN_WORD_KINDS, CRC_VARIANTS, SERIAL_CRC,
                                   SERIAL_HEADER, SERIAL_SECURED_TYPES, SERIAL_UNORDERED_TYPES, STAT_NAMES)

TEMPLATES = Path(__file__).resolve().parents[2] / "templates" / "frames"
#: message counters the node may take beyond the one it last stored: it stores
#: again before taking one beyond that, and after power-on takes the stored
#: bound as the last counter taken (docs/frames.md, Persistence). One store per
#: this many secured frames (a parameter record is 33).
PERSIST_RESERVE = 256


def check_against_design(spec, design):
    """Raise ConfigError unless the frames carry exactly the generated FDI's
    inputs, residuals and banks of every axis, in its order."""
    axes = tuple(a.name for a in design.axes)
    got = {
        "axes": axes,
        "inputs": tuple(n for a, n in design.raw_inputs if a == axes[0]),
        "residuals": tuple(r for a, _, r in design.residuals if a == axes[0]),
        "banks": tuple(b for a, b in design.banks if a == axes[0]),
    }
    for key, val in got.items():
        if getattr(spec, key) != val:
            raise ConfigError(f"[frames].{key} = {list(getattr(spec, key))}, but the FDI design has {list(val)}")


# -- generation -------------------------------------------------------------------
def _crc_table(width, poly):
    top, mask, table = 1 << (width - 1), (1 << width) - 1, []
    for byte in range(256):
        c = byte << (width - 8)
        for _ in range(8):
            c = ((c << 1) ^ poly) if c & top else (c << 1)
        table.append(c & mask)
    return table


def _sha256_k():
    """SHA-256 round constants: the first 32 bits of the fractional parts of the
    cube roots of the first 64 primes (FIPS 180-4, 4.2.2), in exact integers."""
    primes, n = [], 2
    while len(primes) < 64:
        if all(n % p for p in primes):
            primes.append(n)
        n += 1
    out = []
    for p in primes:
        x = p << 96                          # cbrt(p * 2^96) = cbrt(p) * 2^32
        r = int(round(x ** (1.0 / 3.0)))
        while r ** 3 > x:
            r -= 1
        while (r + 1) ** 3 <= x:
            r += 1
        out.append(r & 0xFFFFFFFF)
    return out


def context(spec, fdi_prefix=None, update=True):
    """Template variables (plain data) of a frame specification; ``update``:
    the FDI has a parameter update (``fdi_<name>_update.h``, docs/update.md)."""
    c8, c16 = CRC_VARIANTS[spec.can_crc], CRC_VARIANTS[spec.serial_crc]
    return {
        "spec": spec, "messages": spec.can_messages(), "stat_names": STAT_NAMES,
        "crc8": c8, "crc16": c16, "crc8_table": _crc_table(8, c8["poly"]),
        "crc16_table": _crc_table(16, c16["poly"]), "fdi_prefix": fdi_prefix, "update": update,
        "types": spec.serial_types, "can_header": CAN_HEADER, "can_commands": CAN_COMMANDS,
        "serial_header": SERIAL_HEADER, "serial_crc": SERIAL_CRC,
        "can_kinds": CAN_KINDS,
        "max_can_out": max(spec.n_axes * len(spec.output_values), len(STAT_NAMES), spec.answer_payload // 4),
        "word_kinds": CAN_WORD_KINDS, "secured_kinds": CAN_SECURED_KINDS, "secured_types": SERIAL_SECURED_TYPES,
        "unordered_types": SERIAL_UNORDERED_TYPES, "answer_index": CAN_ANSWER_INDEX, "answer_words": ANSWER_WORDS,
        "persist_reserve": PERSIST_RESERVE,
        "auth": {"mac_bytes": spec.mac_bytes, "serial_base": spec.auth_serial_base, "mac": spec.mac,
                 "segments": spec.can_segments, "data": CAN_SECURED_DATA},
        "sha256_k": _sha256_k(), "word_notes": {
            "parameter": " update: register index and raw 32-bit word of a parameter record (docs/update.md),"
                         " freshness and MAC",
            "control": ": command (" + ", ".join(f"{v} {k}" for k, v in CAN_COMMANDS.items())
                       + "), freshness and MAC, answered by the stats messages",
            "stats": ": one frame statistics counter (stat_index in the stats order, docs/frames.md),"
                     f" or a word of the node's answer to a challenge or sync (stat_index {CAN_ANSWER_INDEX:#x} + k)"},
    }


def _environment():
    return jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)), undefined=jinja2.StrictUndefined,
                              keep_trailing_newline=True, autoescape=False)


def render(spec, fdi_prefix, update=True):
    """``{file name: text}``: ``<name>.dbc``, ``tvcfdi_frames.h/.c`` (codec) and
    ``tvcfdi_node.h/.c`` (frames to FDI steps of the FDI ``fdi_prefix``, e.g.
    ``fdi_fly_safe``, with its parameter update when ``update``, for host, tty
    and target), ``tvcfdi_auth.h/.c`` (MAC and freshness; the key comes at build time)."""
    env = _environment()
    ctx = context(spec, fdi_prefix, update)
    out = {f"{spec.name}.dbc": env.get_template("database.dbc.j2").render(ctx)}
    for name in ("tvcfdi_frames.h", "tvcfdi_frames.c", "tvcfdi_node.h", "tvcfdi_node.c", "tvcfdi_auth.h",
                 "tvcfdi_auth.c"):
        out[name] = env.get_template(name + ".j2").render(ctx)
    return out


def render_dbc(spec):
    """The DBC text of the frame layout ``spec`` (it names no FDI): what a CAN
    tool or log reader decodes with."""
    return _environment().get_template("database.dbc.j2").render(context(spec, "fdi", False))

