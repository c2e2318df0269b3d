"""Frame specification, DBC, generated C codec and its agreement with the
Python codec (cantools, cobs, crccheck)."""
import shutil
import struct
import subprocess

import cantools
import numpy as np
import pytest
from crccheck.crc import Crc8SaeJ1850, Crc16CcittFalse

from codegen.apps.fly_safe import fly_safe_design
from codegen.c.frame_layer import check_against_design, render
from codegen.config.frames import parse_frames
from codegen.config import ConfigError, load_config
from sim_harness.verify.transports import CanCodec, SerialCodec, SerialStream
from sim_harness.verify.transports.auth import key_header, load_key
from sim_harness.verify.transports.node_build import FRAMES_DIR, generated_files, host_library
from sim_harness.verify.transports.node import NodeLibrary

SPEC = load_config().frames
FILES = render(SPEC, "fdi_fly_safe")


def test_committed_frame_files_are_regenerated_byte_identical():
    assert sorted(p.name for p in FRAMES_DIR.iterdir()) == sorted(FILES)
    for name, text in generated_files().items():
        assert (FRAMES_DIR / name).read_text() == text, name


def test_spec_matches_the_generated_fdi():
    check_against_design(SPEC, fly_safe_design(load_config()))


def test_dbc_loads_and_round_trips():
    db = cantools.database.load_string(FILES["fly_safe.dbc"], "dbc")
    again = cantools.database.load_string(db.as_dbc_string(), "dbc")
    def shape(d):
        return [(m.frame_id, m.name, m.length, m.is_fd, m.is_multiplexed(),
                 sorted((s.name, s.start, s.length, s.byte_order, s.is_float, s.is_signed, s.multiplexer_ids)
                        for s in m.signals)) for m in d.messages]
    assert shape(db) == shape(again)
    assert {m.frame_id for m in db.messages} == {m.frame_id for m in SPEC.can_messages()}
    fd = db.get_message_by_frame_id(0x100)
    assert fd.is_fd and fd.length == 32 and fd.get_signal_by_name("beta").is_float
    assert db.get_message_by_frame_id(0x0F0).length == 20     # parameter update: index, word, freshness, MAC
    seg = db.get_message_by_name("FDI_PARAMETER_C")           # classic: the secured payload in 3 segments
    assert seg.length == 8 and seg.is_multiplexed() and sorted(
        (s.name, s.start, s.length) for s in seg.signals if s.multiplexer_ids == [1]) == [
        ("freshness", 16, 32), ("mac_0", 48, 16)]
    control, stats = db.get_message_by_name("FDI_CONTROL"), db.get_message_by_name("FDI_STATS_C")
    assert control.senders == ["HARNESS"] and stats.senders == ["FDI"] and not stats.is_fd
    assert [(s.name, s.start, s.length) for s in stats.signals][2:] == [("stat_index", 16, 16), ("value", 32, 32)]


def test_bad_crc_name_is_refused():
    import tomllib
    raw = tomllib.loads(open(load_config().path, "rb").read().decode())
    raw["frames"]["serial"]["crc"] = "CRC-16/KERMIT"
    with pytest.raises(ConfigError, match="CRC-16/CCITT-FALSE"):
        parse_frames(raw)


@pytest.mark.parametrize("cc, flags", [
    ("gcc", []), ("clang", []),
    ("arm-none-eabi-gcc", ["-mcpu=cortex-m7", "-mthumb", "-mfpu=fpv5-d16", "-mfloat-abi=hard"])])
def test_generated_codec_builds_warning_free(tmp_path, cc, flags):
    if shutil.which(cc) is None:
        pytest.skip(f"{cc} not installed")
    for name, text in FILES.items():
        (tmp_path / name).write_text(text)
    for header in ("fdi_fly_safe.h", "fdi_fly_safe_update.h"):   # the node applies parameter updates
        shutil.copy(FRAMES_DIR.parent / "fly_safe" / header, tmp_path)
    (tmp_path / "tvcfdi_key.h").write_text(key_header(load_key()))   # the build-time key (a test key)
    for src in ("tvcfdi_frames.c", "tvcfdi_node.c", "tvcfdi_auth.c"):
        subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-ffp-contract=off", *flags,
                        '-DTVCFDI_KEY_HEADER="tvcfdi_key.h"', "-c", str(tmp_path / src),
                        "-o", str(tmp_path / (src + ".o"))], check=True)


def test_auth_source_without_a_key_does_not_build(tmp_path):
    (tmp_path / "a.c").write_text(FILES["tvcfdi_auth.c"])
    (tmp_path / "tvcfdi_auth.h").write_text(FILES["tvcfdi_auth.h"])
    proc = subprocess.run(["gcc", "-std=c99", "-c", str(tmp_path / "a.c"), "-o", str(tmp_path / "a.o")],
                          capture_output=True, text=True)
    assert proc.returncode != 0 and "no key: build with -DTVCFDI_KEY_HEADER" in proc.stderr


@pytest.fixture(scope="module")
def echo():
    return NodeLibrary(SPEC, "echo")


def test_crc_check_values_in_c_and_python():
    import ctypes
    lib = ctypes.CDLL(str(host_library("echo")))
    lib.tf_serial_crc.restype = ctypes.c_uint16
    lib.tf_crc8_update.restype = ctypes.c_uint8
    assert lib.tf_serial_crc(b"123456789", 9) == 0x29B1 == Crc16CcittFalse.calc(b"123456789")
    assert lib.tf_crc8_update(0xFF, b"123456789", 9) ^ 0xFF == 0x4B == Crc8SaeJ1850.calc(b"123456789")


SPECIAL = np.array([0.0, -0.0, np.inf, -np.inf, 1e-45, -3.4e38, np.float32(np.pi), 1.5e-39,
                    7.0, -1.0, 2.5, 1e10], np.float32)


def test_serial_floats_travel_bit_exactly(echo):
    echo.reset()
    codec = SerialCodec(SPEC)
    x = np.concatenate([SPECIAL, np.frombuffer(struct.pack("<I", 0x7FC00001), np.float32)])[:12]
    reply = echo.serial_bytes(codec.encode("sample", 0, codec.sample_payload(x)))
    (st, frame), = SerialStream(codec).feed(reply)
    assert st == "rx_ok" and codec.names[frame.type] == "output"
    seq, res, status = codec.output_values(frame.payload)
    want = np.concatenate([x[[0, 1, 2, 3, 4]], x[[6, 7, 8, 9, 10]]])
    assert seq == 0 and res.view(np.uint32).tolist() == want.view(np.uint32).tolist()


@pytest.mark.parametrize("fd", [True, False])
def test_can_python_and_c_agree_bit_for_bit(echo, fd):
    echo.reset()
    codec = CanCodec(SPEC, FILES["fly_safe.dbc"])
    out, counters = [], {}

    def counter(fid):
        counters[fid] = counters.get(fid, -1) + 1
        return counters[fid]
    for a in range(SPEC.n_axes):
        for fid, data in codec.encode_values("input", a, fd, 9, SPECIAL[6 * a:6 * a + 6], counter):
            out += echo.can_frame(fid, data)
    assert len(out) == SPEC.n_axes * (1 if fd else 7)
    got = {}
    for fid, data in out:
        st, layout, sig = codec.decode(fid, data)
        assert st == "rx_ok" and sig["sample"] == 9
        for name, _ in ([layout.values[sig["mux"]]] if layout.mux else layout.values):
            got[(layout.axis, name)] = sig[name]
    for a in range(SPEC.n_axes):
        for k, r in enumerate(SPEC.residuals):
            assert np.float32(got[(a, r)]).view(np.uint32) == SPECIAL[6 * a + k % 6].view(np.uint32)
        assert got[(a, "status_power_stage")] == 0 and got[(a, "status_mechanical")] == 1
    assert echo.stats()["rx_ok"] == SPEC.n_axes * (1 if fd else 6)


def test_cobs_python_and_c_agree(echo):
    echo.reset()
    codec = SerialCodec(SPEC)
    rng = np.random.default_rng(1)
    for k in range(50):
        payload = bytes(rng.integers(0, 3, int(rng.integers(0, SPEC.max_payload + 1)), dtype=np.uint8))
        frame = codec.encode("echo", k, payload)
        (st, f), = SerialStream(codec).feed(echo.serial_bytes(frame))
        assert st == "rx_ok" and f.payload == payload


def test_the_dbc_alone_is_the_dbc_of_the_whole_rendering():
    """render_dbc (what CAN tools and the log reader decode with) names no FDI:
    the same text as the full rendering's, whatever the FDI's prefix."""
    from codegen.c.frame_layer import render_dbc

    assert render_dbc(SPEC) == FILES[f"{SPEC.name}.dbc"] == render(SPEC, "fdi_other", False)[f"{SPEC.name}.dbc"]
