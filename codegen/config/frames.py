"""``[frames]``: the frame specification as plain data.

A :class:`FrameSpec` says what travels (the FDI's raw inputs, residuals and
status words of one axis, in the firmware's order), how CAN messages are laid
out (CAN FD: one frame per axis and direction; classic CAN: one value per
frame, multiplexed) and how serial frames are built
(``[version | type | sequence | payload | CRC-16]``, COBS, 0x00 delimiter).
Layouts are in docs/frames.md; the files made from it (DBC, C codec and
node) by :mod:`codegen.c.frame_layer`.
"""
from __future__ import annotations

from dataclasses import dataclass
from codegen.config.values import ConfigError

#: exact CRC parameters of the names the specification may give
CRC_VARIANTS = {
    "CRC-8/SAE-J1850": dict(width=8, poly=0x1D, init=0xFF, xorout=0xFF, check=0x4B),
    "CRC-16/CCITT-FALSE": dict(width=16, poly=0x1021, init=0xFFFF, xorout=0x0000, check=0x29B1),
}
#: CAN FD data lengths (ISO 11898-1): a payload is padded up to the next one
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
#: bytes before the values in every CAN message: crc, counter(+mux), sample u16
CAN_HEADER = 4
#: serial frame header (version, type, sequence u16) and trailer (CRC-16)
SERIAL_HEADER, SERIAL_CRC = 4, 2
#: frame statistics counters, in the order of the C struct and the stats payload
STAT_NAMES = ("rx_ok", "rx_crc", "rx_framing", "rx_length", "rx_oversize", "rx_version", "rx_unknown",
              "rx_duplicate", "rx_reordered", "rx_window", "rx_lost", "rx_incomplete", "tx_frames", "samples",
              "rx_auth", "rx_stale")
#: MACs the specification may name: (hash, bytes kept)
MAC_VARIANTS = {"HMAC-SHA-256/64": ("sha256", 8)}
#: CAN message kinds that carry a secured payload [data | freshness u32 | MAC]
#: (docs/frames.md, Authentication); classic CAN splits it into 6-byte segments
CAN_SECURED_KINDS = ("parameter", "control")
#: serial frame types whose payload is secured (harness -> FDI)
SERIAL_SECURED_TYPES = ("parameter", "reset", "stats_request")
#: bytes of data (index u16, word u32) in a secured CAN message
CAN_SECURED_DATA = 6
#: commands of the CAN control message (bytes 2-3); both are answered by the
#: stats messages, one counter each
CAN_COMMANDS = {"reset": 1, "stats_request": 2}
#: CAN message kinds, in the order of the C's TF_CAN_KIND_* codes
CAN_KINDS = ("parameter", "input", "output", "control", "stats")
#: CAN message kinds with one (index u16, 32-bit word) pair after the crc and counter
CAN_WORD_KINDS = ("parameter", "control", "stats")
#: ids each CAN variant's table gives
CAN_ID_KEYS = ("input_id", "output_id", "parameter_id", "control_id", "stats_id")
SERIAL_TYPES = ("sample", "output", "parameter", "echo", "reset", "stats_request", "stats")


@dataclass(frozen=True)
class CanMessage:
    """One CAN message: ``kind`` is input, output, or one of the word kinds
    (parameter, control, stats: an index u16 and a 32-bit word); ``values``
    (name, C type) after the 4-byte header (word kinds: the index and the
    word); ``mux`` True for classic one-value-per-frame messages."""

    name: str
    frame_id: int
    kind: str
    axis: int
    axis_name: str
    fd: bool
    length: int
    values: tuple
    mux: bool

    @property
    def sender(self):
        """DBC node that sends it: the FDI for outputs and stats, else the harness."""
        return "FDI" if self.kind in ("output", "stats") else "HARNESS"

    @property
    def receiver(self):
        return "HARNESS" if self.sender == "FDI" else "FDI"


@dataclass(frozen=True)
class FrameSpec:
    name: str
    schema: int
    axes: tuple
    inputs: tuple
    units: tuple
    residuals: tuple
    banks: tuple
    can_crc: str
    counter_bits: int
    nominal_bitrate: int
    data_bitrate: int
    can_ids: dict          # {"fd"|"classic": {CAN_ID_KEYS: id}}
    serial_version: int
    serial_crc: str
    max_payload: int
    baudrate: int
    serial_types: dict     # {type name: code}
    max_lanes: int = 1     # parallel serial links the node merges (docs/frames.md, Lanes)
    sequence_window: int = 1024   # serial: sequences ahead (lost frames) or behind (late) a frame may be
    resync_frames: int = 4        # serial: consecutive frames beyond the window that move it (a long gap)
    mac: str = "HMAC-SHA-256/64"   # MAC of the secured messages (docs/frames.md, Authentication)
    auth_serial_base: int = 0x1000  # auth_id of serial type t: base + t (CAN: the message id)

    # -- sizes ---------------------------------------------------------------
    @property
    def n_axes(self):
        return len(self.axes)

    @property
    def output_values(self):
        """(name, C type) of one axis's output values: residuals then status words."""
        return tuple((r, "float") for r in self.residuals) + tuple((f"status_{b}", "uint32_t")
                                                                    for b in self.banks)

    @property
    def sample_payload(self):
        """Serial sample payload size: every axis's inputs as float32."""
        return 4 * self.n_axes * len(self.inputs)

    @property
    def output_payload(self):
        """Serial output payload: input sequence u16, residuals, status words."""
        return 2 + 4 * self.n_axes * (len(self.residuals) + len(self.banks))

    @property
    def stats_payload(self):
        return 4 * len(STAT_NAMES)

    @property
    def parameter_payload(self):
        """Parameter reply payload (FDI -> harness): index u16, word u32."""
        return 6

    @property
    def mac_bytes(self):
        return MAC_VARIANTS[self.mac][1]

    @property
    def auth_trailer(self):
        """Bytes a secured payload adds after its data: freshness u32 and the MAC."""
        return 4 + self.mac_bytes

    @property
    def secured_parameter_payload(self):
        """Parameter request payload (harness -> FDI): index, word, freshness, MAC."""
        return self.parameter_payload + self.auth_trailer

    @property
    def can_segments(self):
        """Classic CAN frames (6 bytes each after crc and counter) of one secured payload."""
        return -(-(CAN_SECURED_DATA + self.auth_trailer) // 6)

    @property
    def max_encoded(self):
        """Largest COBS-encoded serial frame, without its delimiter."""
        raw = SERIAL_HEADER + self.max_payload + SERIAL_CRC
        return raw + raw // 254 + 1

    # -- CAN messages ----------------------------------------------------------
    def can_messages(self):
        msgs = []
        for variant, fd in (("fd", True), ("classic", False)):
            ids = self.can_ids[variant]
            tag = "" if fd else "_C"
            for kind, index in (("parameter", "param_index"), ("control", "command"), ("stats", "stat_index")):
                secured = kind in CAN_SECURED_KINDS
                length = _fd_length(2 + CAN_SECURED_DATA + self.auth_trailer) if secured and fd else 8
                msgs.append(CanMessage(f"FDI_{kind.upper()}{tag}", ids[f"{kind}_id"], kind, 0, "", fd, length,
                                       ((index, "uint16_t"), ("value", "uint32_t")), secured and not fd))
            for a, axis in enumerate(self.axes):
                ins = tuple((n, "float") for n in self.inputs)
                for kind, values, base in (("input", ins, ids["input_id"]),
                                           ("output", self.output_values, ids["output_id"])):
                    length = _fd_length(CAN_HEADER + 4 * len(values)) if fd else 8
                    msgs.append(CanMessage(f"FDI_{kind.upper()}_{axis.upper()}{tag}", base + a, kind, a, axis,
                                           fd, length, values, not fd))
        return tuple(msgs)


def _fd_length(n):
    for length in FD_LENGTHS:
        if length >= n:
            return length
    raise ConfigError(f"a CAN FD payload of {n} bytes exceeds 64")


def _get(table, key, where, kind):
    if key not in table:
        raise ConfigError(f"{where}: missing '{key}'")
    val = table[key]
    if kind is int and (isinstance(val, bool) or not isinstance(val, int)):
        raise ConfigError(f"{where}.{key}: {val!r} is not an integer")
    if kind is list and not (isinstance(val, list) and val and all(isinstance(v, str) for v in val)):
        raise ConfigError(f"{where}.{key}: expected a non-empty list of names")
    if kind is str and not isinstance(val, str):
        raise ConfigError(f"{where}.{key}: {val!r} is not a string")
    return tuple(val) if kind is list else val


def parse_frames(raw, path="config", axes=None):
    """A :class:`FrameSpec` from a parsed configuration dict (its ``[frames]``
    table); ``axes`` default to the configuration's ``[axes]`` in file order."""
    fr = raw.get("frames")
    if not isinstance(fr, dict):
        raise ConfigError(f"{path}: missing table [frames]")
    w = f"{path}: [frames]"
    axes = tuple(axes if axes is not None else raw.get("axes", {}))
    if not axes:
        raise ConfigError(f"{path}: no [axes] for the frames")
    inputs, units = _get(fr, "inputs", w, list), _get(fr, "units", w, list)
    if len(units) != len(inputs):
        raise ConfigError(f"{w}.units: {len(units)} units for {len(inputs)} inputs")
    can = fr.get("can", {})
    ser = fr.get("serial", {})
    crc8, crc16 = _get(can, "crc", f"{w}.can", str), _get(ser, "crc", f"{w}.serial", str)
    if crc8 not in CRC_VARIANTS or CRC_VARIANTS[crc8]["width"] != 8:
        raise ConfigError(f"{w}.can.crc: {crc8!r}; supported: CRC-8/SAE-J1850")
    if crc16 not in CRC_VARIANTS or CRC_VARIANTS[crc16]["width"] != 16:
        raise ConfigError(f"{w}.serial.crc: {crc16!r}; supported: CRC-16/CCITT-FALSE")
    if _get(can, "counter_bits", f"{w}.can", int) != 4:
        raise ConfigError(f"{w}.can.counter_bits: only 4 (low nibble of byte 1) is laid out")
    ids = {v: {k: _get(can.get(v, {}), k, f"{w}.can.{v}", int)
               for k in CAN_ID_KEYS} for v in ("fd", "classic")}
    types = {t: _get(ser.get("types", {}), t, f"{w}.serial.types", int) for t in SERIAL_TYPES}
    auth = fr.get("auth", {})
    mac = _get(auth, "mac", f"{w}.auth", str)
    if mac not in MAC_VARIANTS:
        raise ConfigError(f"{w}.auth.mac: {mac!r}; supported: {', '.join(MAC_VARIANTS)}")
    base = _get(auth, "serial_auth_base", f"{w}.auth", int)
    if not 0x800 <= base <= 0xFF00:
        raise ConfigError(f"{w}.auth.serial_auth_base: {base:#x}; must be 0x800..0xFF00 (above every CAN id)")
    spec = FrameSpec(
        name=raw.get("meta", {}).get("name", "fdi"), schema=_get(fr, "schema", w, int), axes=axes,
        inputs=inputs, units=units, residuals=_get(fr, "residuals", w, list), banks=_get(fr, "banks", w, list),
        can_crc=crc8, counter_bits=4, nominal_bitrate=_get(can, "nominal_bitrate", f"{w}.can", int),
        data_bitrate=_get(can, "data_bitrate", f"{w}.can", int), can_ids=ids,
        serial_version=_get(ser, "version", f"{w}.serial", int), serial_crc=crc16,
        max_payload=_get(ser, "max_payload", f"{w}.serial", int), baudrate=_get(ser, "baudrate", f"{w}.serial", int),
        serial_types=types, max_lanes=int(ser.get("max_lanes", 1)), mac=mac, auth_serial_base=base,
        **{k: _get(ser, k, f"{w}.serial", int) for k in ("sequence_window", "resync_frames") if k in ser})
    _check(spec, w)
    return spec


def _check(spec, w):
    all_ids = [m.frame_id for m in spec.can_messages()]
    if len(set(all_ids)) != len(all_ids) or max(all_ids) > 0x7FF or min(all_ids) < 0:
        raise ConfigError(f"{w}.can: message ids overlap or leave the 11-bit range: {sorted(all_ids)}")
    if len(spec.output_values) > 16 or len(spec.inputs) > 16:
        raise ConfigError(f"{w}: a classic CAN multiplexer (4 bits) selects at most 16 values")
    need = max(spec.sample_payload, spec.output_payload, spec.stats_payload, spec.secured_parameter_payload)
    if spec.max_payload < need or spec.max_payload > 250:
        raise ConfigError(f"{w}.serial.max_payload: {spec.max_payload}; must be {need}..250")
    if spec.can_segments != 3:
        raise ConfigError(f"{w}.auth.mac: the classic CAN layout has 3 segments; {spec.mac} needs {spec.can_segments}")
    if spec.max_lanes not in (1, 2, 4, 8):
        raise ConfigError(f"{w}.serial.max_lanes: {spec.max_lanes}; must be 1, 2, 4 or 8 (a divisor of 2^16)")
    if not 1 <= spec.sequence_window <= 0x7FFF:
        raise ConfigError(f"{w}.serial.sequence_window: {spec.sequence_window}; must be 1..32767 (half the "
                          "16-bit sequence)")
    if not 2 <= spec.resync_frames <= 64:
        raise ConfigError(f"{w}.serial.resync_frames: {spec.resync_frames}; must be 2..64")
    codes = list(spec.serial_types.values())
    if len(set(codes)) != len(codes) or not all(0 < c < 256 for c in codes):
        raise ConfigError(f"{w}.serial.types: codes must be distinct, 1..255")
