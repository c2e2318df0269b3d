"""Authentication of control messages and parameter records (docs/frames.md,
Authentication), the harness's side: HMAC-SHA-256 from the ``cryptography``
package, truncated to the frame specification's MAC length, over
``auth_id u16 | freshness u32 | data`` (little endian); a secured payload is
``data | freshness u32 | MAC``.

The key lives in a key file named at build and run time, never in the
repository: hex text, 16..64 bytes, from ``TVCFDI_KEY_FILE`` or an explicit
path. ``python3 -m sim_harness.verify.transports.auth new KEY_FILE`` makes one (mode
0600); ``... header KEY_FILE OUT.h`` writes the C header the build includes
(``-DTVCFDI_KEY_HEADER``).
"""
from __future__ import annotations

import os
import stat
import struct
import sys
import warnings
from dataclasses import dataclass
from hmac import compare_digest   # constant-time compare (the MAC itself: cryptography)
from pathlib import Path

from cryptography.hazmat.primitives import hashes, hmac

from codegen.config import ConfigError
from codegen.config.files import write_atomic

KEY_ENV = "TVCFDI_KEY_FILE"
KEY_BYTES = (16, 64)
#: the largest key file read: 64 bytes as hex with generous whitespace
MAX_KEY_FILE = 4096
#: the repository: no key file (or header made from one) may live in it
ROOT = Path(__file__).resolve().parents[3]


class KeyFileError(ConfigError):
    """No key file, or one that is not a key (the message names it)."""


class KeyFilePermissionWarning(UserWarning):
    """A key file that users other than its owner may read."""


def key_file(path=None):
    """The key file: ``path``, else ``$TVCFDI_KEY_FILE``."""
    path = path if path is not None else os.environ.get(KEY_ENV)
    if not path:
        raise KeyFileError(f"no key file: set {KEY_ENV} to one (make one with "
                        f"'python3 -m sim_harness.verify.transports.auth new PATH'), never a file in the repository")
    return Path(path)


def outside_repository(path, what="key file"):
    """``path`` unless it (or what a symlink in it points to) lies inside this
    repository, where a secret would be one ``git add`` from being published."""
    path = Path(path)
    real = path.resolve()
    if real == ROOT or ROOT in real.parents:
        raise KeyFileError(f"{what} {path}: inside the repository ({ROOT}); keep keys and the headers made "
                           "from them outside it")
    return path


def load_key(path=None):
    """The key bytes of a key file (hex text; whitespace ignored). Refuses a
    file inside the repository, anything but a regular file, more than
    :data:`MAX_KEY_FILE` bytes, a length outside :data:`KEY_BYTES` and a key
    whose bytes are all the same (all zero); warns
    (:class:`KeyFilePermissionWarning`) when group or others may read it."""
    path = outside_repository(key_file(path))
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0))
    except OSError as exc:
        raise KeyFileError(f"key file {path}: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise KeyFileError(f"key file {path}: not a regular file")
        if st.st_size > MAX_KEY_FILE:
            raise KeyFileError(f"key file {path}: {st.st_size} bytes; a key file holds at most {MAX_KEY_FILE}")
        raw = os.read(fd, MAX_KEY_FILE + 1)
    except OSError as exc:
        raise KeyFileError(f"key file {path}: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    if len(raw) > MAX_KEY_FILE:         # grew since the fstat
        raise KeyFileError(f"key file {path}: more than {MAX_KEY_FILE} bytes; not a key file")
    if st.st_mode & 0o044:
        warnings.warn(f"key file {path}: readable by group/others (mode {st.st_mode & 0o777:o}); "
                      f"chmod 600 {path}", KeyFilePermissionWarning, stacklevel=2)
    try:
        key = bytes.fromhex("".join(raw.decode("ascii").split()))
    except (UnicodeDecodeError, ValueError):
        raise KeyFileError(f"key file {path}: not hex text") from None
    if not KEY_BYTES[0] <= len(key) <= KEY_BYTES[1]:
        raise KeyFileError(f"key file {path}: {len(key)} bytes; a key has {KEY_BYTES[0]}..{KEY_BYTES[1]}")
    if len(set(key)) == 1:
        raise KeyFileError(f"key file {path}: every byte of the key is 0x{key[0]:02x}: not a key "
                           "(make one with 'python3 -m sim_harness.verify.transports.auth new PATH')")
    return key


def new_key_file(path, nbytes=32):
    """Write a fresh random key (``os.urandom``) to ``path``, mode 0600, whole or
    not at all (written beside it, then linked); refuses an existing file and
    a path inside the repository."""
    path = outside_repository(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(os.urandom(nbytes).hex() + "\n")
        os.link(tmp, path)
    finally:
        os.unlink(tmp)
    return path


def write_private(path, text):
    """``text`` into ``path``, mode 0600, whole or not at all (a temporary beside it,
    renamed); never inside the repository (``text`` holds the key)."""
    return write_atomic(outside_repository(path, "key header"), text, mode=0o600)


def key_header(key):
    """C header text defining ``TF_KEY_INIT`` (the key's bytes, braced) for tvcfdi_auth.c."""
    rows = [", ".join(f"0x{b:02X}u" for b in key[i:i + 8]) for i in range(0, len(key), 8)]
    return ("/* key for tvcfdi_auth.c, made at build time from a key file; keep it out of the repository */\n"
            "#define TF_KEY_INIT { \\\n    " + ", \\\n    ".join(rows) + " \\\n}\n")


#: the last message counter and the last epoch (32 bits each)
COUNTER_MAX = EPOCH_MAX = 0xFFFFFFFF
#: bits of the answer's state word (tvcfdi_node.h TF_SYNC_*)
SYNC_STATE = {"synced": 1, "restored": 2, "store_failed": 4}


def check_freshness(freshness, frames=1):
    """``freshness`` as an int when it leaves room for ``frames`` secured frames
    (counters freshness .. freshness + frames - 1 <= 2^32 - 1), else ValueError."""
    if isinstance(freshness, bool) or not isinstance(freshness, int):
        raise ValueError(f"freshness {freshness!r}: not an integer")
    if not 1 <= freshness <= COUNTER_MAX:
        raise ValueError(f"freshness {freshness}: must be 1..{COUNTER_MAX} (a 32-bit message counter above 0)")
    if freshness + frames - 1 > COUNTER_MAX:
        raise ValueError(f"freshness {freshness}: leaves {COUNTER_MAX - freshness + 1} counter values, the run "
                         f"needs {frames} secured frames; start lower (each run begins with a resynchronisation "
                         "that sets the device's counter to freshness - 1 in a new epoch)")
    return freshness


@dataclass(frozen=True)
class SyncAnswer:
    """The node's answer to a challenge or sync (docs/frames.md, Resynchronisation):
    the challenge's nonce, its state bits (:data:`SYNC_STATE`), its epoch and
    the last message counter it took."""

    nonce: int
    state: int
    epoch: int
    last: int

    @property
    def synced(self):
        return bool(self.state & SYNC_STATE["synced"])


class Authenticator:
    """Signs and checks secured payloads with ``key``; ``freshness`` is the next
    message counter to send (each :meth:`secure` takes one), ``epoch`` the
    freshness epoch the MACs are computed under (the device's, from a
    resynchronisation), ``last`` the counter of the last payload :meth:`check` took."""

    def __init__(self, key, mac_bytes=8, freshness=1, epoch=0):
        self.key, self.mac_bytes = bytes(key), mac_bytes
        self.freshness, self.last, self.epoch = int(freshness), 0, int(epoch)

    def mac(self, auth_id, freshness, data, epoch=None):
        """First ``mac_bytes`` of HMAC-SHA-256(key, auth_id u16 | epoch u32 | freshness u32 | data)."""
        epoch = self.epoch if epoch is None else epoch
        h = hmac.HMAC(self.key, hashes.SHA256())
        h.update(struct.pack("<HII", auth_id & 0xFFFF, epoch & EPOCH_MAX, freshness & COUNTER_MAX) + bytes(data))
        return h.finalize()[:self.mac_bytes]

    def secure(self, auth_id, data, freshness=None):
        """``data | freshness u32 | MAC``; without ``freshness`` the next counter value."""
        if freshness is None:
            freshness, self.freshness = self.freshness, self.freshness + 1
        if not 0 < freshness <= COUNTER_MAX:
            raise ValueError(f"freshness {freshness}: 1..2^32-1 (the 32-bit counter is used up: resynchronise)")
        return bytes(data) + struct.pack("<I", freshness) + self.mac(auth_id, freshness, data)

    def check(self, auth_id, secured):
        """"rx_ok" (and ``last`` advances), "rx_auth" (no or wrong MAC) or "rx_stale"
        (authentic, freshness not above ``last``), as the C node."""
        n = len(secured) - 4 - self.mac_bytes
        if n < 0:
            return "rx_auth"
        data, fresh = secured[:n], struct.unpack("<I", secured[n:n + 4])[0]
        if not compare_digest(self.mac(auth_id, fresh, data), secured[n + 4:]):
            return "rx_auth"
        if fresh <= self.last:
            return "rx_stale"
        self.last = fresh
        return "rx_ok"

    def sync_request(self, auth_id, epoch, data):
        """A resynchronisation request ``data | epoch u32 | MAC``, the MAC over
        (auth_id, epoch, epoch, data): valid only while the device is in ``epoch``."""
        if not 0 <= epoch < EPOCH_MAX:
            raise ValueError(f"epoch {epoch}: the device's epochs are used up (or not a 32-bit value)")
        return bytes(data) + struct.pack("<I", epoch) + self.mac(auth_id, epoch, data, epoch=epoch)

    def answer(self, auth_id, payload, nonce):
        """The :class:`SyncAnswer` in a payload ``nonce | state | epoch | last |
        MAC`` whose MAC (over auth_id, epoch, last, nonce | state) is right and
        whose nonce is ``nonce``; ValueError otherwise (a forged or replayed answer)."""
        payload = bytes(payload)
        if len(payload) != 16 + self.mac_bytes:
            raise ValueError(f"answer of {len(payload)} bytes; expected {16 + self.mac_bytes}")
        got = SyncAnswer(*struct.unpack("<4I", payload[:16]))
        if not compare_digest(self.mac(auth_id, got.last, payload[:8], epoch=got.epoch), payload[16:]):
            raise ValueError("the device's answer is not authentic (wrong MAC: another key, or forged)")
        if got.nonce != nonce:
            raise ValueError(f"the device's answer is for nonce {got.nonce:#010x}, not {nonce:#010x} (replayed)")
        return got


def main(argv=None):
    """``new KEY_FILE`` | ``header KEY_FILE OUT.h``; exit 2 with a message on bad input."""
    argv = sys.argv[1:] if argv is None else argv
    try:
        if len(argv) == 2 and argv[0] == "new":
            path = new_key_file(argv[1])
            print(f"wrote a new {len(load_key(path))}-byte key to {path} (mode 0600); name it in {KEY_ENV} "
                  "or --key-file, and keep it out of the repository")
        elif len(argv) == 3 and argv[0] == "header":
            path = write_private(argv[2], key_header(load_key(argv[1])))
            print(f"wrote {path} (mode 0600): TF_KEY_INIT for tvcfdi_auth.c (-DTVCFDI_KEY_HEADER)")
        else:
            print("usage: python3 -m sim_harness.verify.transports.auth new KEY_FILE | header KEY_FILE OUT.h",
                  file=sys.stderr)
            return 2
    except FileExistsError as exc:
        print(f"error: {argv[1]}: exists; a key file is never overwritten", file=sys.stderr)
        return 2
    except (ConfigError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
