"""The object code of generated C, for comparing two renderings: each C file
compiled as the pipeline compiles it (host gcc, and arm-none-eabi-gcc for the
Cortex-M7; :data:`codegen.c.build_rules.FLAGS`, no ``-g``) to a relocatable
object, and the objects compared byte for byte, then section by section to
say where they differ.

Without debug information an object holds the machine code (``.text*``), the
constant and initialised data (``.rodata*``, ``.data*``), the relocations,
the symbol table and the compiler's ``.comment``; a comment, a macro name or
whitespace in the source changes none of them (the file name in the symbol
table is the same when both files have the same name). Byte-identical objects
therefore mean identical machine code; a different object is reported by the
sections whose bytes differ.
"""
from __future__ import annotations

import shutil
import struct
import subprocess
from pathlib import Path

from codegen.c.build_rules import FLAGS

#: compiler and flags per target
TARGETS = {"host": ("gcc", FLAGS["strict"] + FLAGS["host"]),
           "m7": ("arm-none-eabi-gcc", FLAGS["strict"] + FLAGS["m7"])}


class ObjectCodeError(RuntimeError):
    """A compiler is missing or a file does not compile; the message says which."""


def compile_object(source, target, out, include=(), defines=()):
    """Compile ``source`` for ``target`` ("host" or "m7") to the object ``out``
    (``-c``; headers from the source's directory and ``include``; ``defines``:
    ``-D`` arguments)."""
    cc, flags = TARGETS[target]
    if shutil.which(cc) is None:
        raise ObjectCodeError(f"{cc} not found (apt-get install {'gcc' if target == 'host' else 'gcc-arm-none-eabi'})")
    source = Path(source)
    cmd = [cc, *flags, "-I", str(source.parent), *(a for d in include for a in ("-I", str(d))),
           *(f"-D{d}" for d in defines), "-c", "-o", str(out), str(source)]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise ObjectCodeError(f"{target} build of {source} failed:\n$ {' '.join(cmd)}\n{res.stderr}")
    return Path(out)


def sections(obj):
    """``{section name: bytes}`` of an ELF relocatable object (32 or 64 bit,
    little endian), every section but the empty ones (NOBITS sections as
    their size)."""
    data = Path(obj).read_bytes()
    if data[:4] != b"\x7fELF" or data[5] != 1:
        raise ObjectCodeError(f"{obj}: not a little-endian ELF object")
    wide = data[4] == 2
    if wide:
        shoff, = struct.unpack_from("<Q", data, 0x28)
        shentsize, shnum, shstrndx = struct.unpack_from("<HHH", data, 0x3A)
        header = "<IIQQQQIIQQ"
    else:
        shoff, = struct.unpack_from("<I", data, 0x20)
        shentsize, shnum, shstrndx = struct.unpack_from("<HHH", data, 0x2E)
        header = "<IIIIIIIIII"
    heads = [struct.unpack_from(header, data, shoff + k * shentsize) for k in range(shnum)]
    names_at = heads[shstrndx][4]
    out = {}
    for name_off, kind, _flags, _addr, offset, size, *_ in heads[1:]:
        end = data.index(b"\0", names_at + name_off)
        name = data[names_at + name_off:end].decode()
        body = size.to_bytes(8, "little") if kind == 8 else data[offset:offset + size]   # 8: SHT_NOBITS
        if size:
            out[name] = out.get(name, b"") + body
    return out


def differing_sections(a, b):
    """Names of the sections whose bytes differ between objects ``a`` and
    ``b`` (present in one only, or with other bytes); [] for identical code."""
    sa, sb = sections(a), sections(b)
    return sorted(n for n in set(sa) | set(sb) if sa.get(n) != sb.get(n))


def compare_sources(before, after, work, targets=("host", "m7"), include_before=(), include_after=(), defines=()):
    """Compile two versions of one C file (same file name, each beside its own
    headers) for every target; ``[(target, identical, differing sections)]``."""
    before, after, work = Path(before), Path(after), Path(work)
    rows = []
    for target in targets:
        objs = []
        for side, src, inc in (("before", before, include_before), ("after", after, include_after)):
            d = work / target / side
            d.mkdir(parents=True, exist_ok=True)
            objs.append(compile_object(src, target, d / (src.stem + ".o"), inc, defines))
        same = objs[0].read_bytes() == objs[1].read_bytes()
        rows.append((target, same, [] if same else differing_sections(*objs)))
    return rows


def without_comments(text):
    """C source ``text`` with every comment replaced by one space (as the
    compiler's translation phase 3 does) and the layout normalised: runs of
    blanks collapsed, lines stripped, empty lines dropped. String and
    character literals are kept as they are; line breaks are kept (they end
    preprocessor directives)."""
    out, i, n = [], 0, len(text)
    while i < n:
        ch = text[i]
        if text.startswith("/*", i):
            end = text.find("*/", i + 2)
            if end < 0:
                raise ObjectCodeError("unterminated comment")
            out.append(" ")
            i = end + 2
        elif text.startswith("//", i):
            end = text.find("\n", i)
            i = n if end < 0 else end
            out.append(" ")
        elif ch in "\"'":
            j = i + 1
            while j < n and text[j] != ch:
                j += 2 if text[j] == "\\" else 1
            out.append(text[i:j + 1])
            i = j + 1
        else:
            out.append(ch)
            i += 1
    lines = (" ".join(line.split()) for line in "".join(out).splitlines())
    return "\n".join(line for line in lines if line) + "\n"
