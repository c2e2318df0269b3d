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
from hmac import compare_digest   # constant-time compare (the MAC itself: cryptography)
from pathlib import Path

from cryptography.hazmat.primitives import hashes, hmac

from codegen.config import ConfigError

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
    path = outside_repository(path, "key header")
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def key_header(key):
    """C header text defining ``TF_KEY_INIT`` (the key's bytes, braced) for tvcfdi_auth.c."""
    rows = [", ".join(f"0x{b:02X}u" for b in key[i:i + 8]) for i in range(0, len(key), 8)]
    return ("/* key for tvcfdi_auth.c, made at build time from a key file; keep it out of the repository */\n"
            "#define TF_KEY_INIT { \\\n    " + ", \\\n    ".join(rows) + " \\\n}\n")


class Authenticator:
    """Signs and checks secured payloads with ``key``; ``freshness`` is the next
    value to send (a monotonic counter: each :meth:`secure` takes one), ``last``
    the freshness of the last payload :meth:`check` took."""

    def __init__(self, key, mac_bytes=8, freshness=1):
        self.key, self.mac_bytes = bytes(key), mac_bytes
        self.freshness, self.last = int(freshness), 0

    def mac(self, auth_id, freshness, data):
        """First ``mac_bytes`` of HMAC-SHA-256(key, auth_id u16 | freshness u32 | data)."""
        h = hmac.HMAC(self.key, hashes.SHA256())
        h.update(struct.pack("<HI", auth_id & 0xFFFF, freshness & 0xFFFFFFFF) + bytes(data))
        return h.finalize()[:self.mac_bytes]

    def secure(self, auth_id, data, freshness=None):
        """``data | freshness u32 | MAC``; without ``freshness`` the next counter value."""
        if freshness is None:
            freshness, self.freshness = self.freshness, self.freshness + 1
        if not 0 < freshness <= 0xFFFFFFFF:
            raise ValueError(f"freshness {freshness}: 1..2^32-1 (the 32-bit counter is used up)")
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
