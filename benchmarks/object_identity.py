"""Does a change to the generator change the machine code it ships? The C
that revision BASE generates and the C the working tree generates, compiled
with the pipeline's flags for the host (gcc) and the Cortex-M7
(arm-none-eabi-gcc) without debug information, compared object by object
(byte for byte; else the sections that differ): codegen.c.object_code.

The C compared:

* the committed outputs, generated/fly_safe (FDI, update, replay),
  generated/fly_safe_q31 and generated/fly_safe_frames (codec, node, auth;
  a placeholder all-zero key header so that the auth file compiles): taken
  from each tree as committed (tests/test_firmware_device.py keeps them equal
  to what each tree's generator writes);
* ``tvcfdi generate`` of example models (the command in each model file's
  header), run in each tree, float32 and q31.

    python3 benchmarks/object_identity.py --base main [--models mechanical,servo_drive] [--arith float32,q31]

Prints one line per file and target; exit status 1 when an object differs.
"""
from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from codegen.c.object_code import compare_sources  # noqa: E402
from sim_harness.verify.transports.auth import key_header  # noqa: E402

COMMITTED = ("generated/fly_safe", "generated/fly_safe_q31", "generated/fly_safe_frames")
KEY_HEADER = "tvcfdi_key.h"
DEFAULT_MODELS = ("mechanical", "servo_drive", "two_tank", "heater_tf")


def export(rev, into):
    """The tree of git revision ``rev`` in ``into`` (git archive)."""
    into.mkdir(parents=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", rev], capture_output=True,
                             check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into


def generate(tree, model, arith, out):
    """Run the model file's own ``tvcfdi generate`` line in ``tree``."""
    path = tree / "examples" / "models" / f"{model}.toml"
    line = next(ln[1:].strip() for ln in path.read_text().splitlines() if ln.startswith("# tvcfdi generate"))
    argv = shlex.split(line)[2:]
    argv[argv.index("--out") + 1] = str(out)
    cmd = [sys.executable, "-m", "tvcfdi.main", "generate", *argv, "--arith", arith, "--quiet"]
    env = dict(os.environ, PYTHONPATH=str(tree))
    res = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"{tree}: {' '.join(cmd)} failed:\n{res.stdout}{res.stderr}")
    return out


def pairs(base, work, models, ariths, scratch):
    """``[(label, before .c, after .c, include dirs before, include dirs after)]``."""
    out = []
    for rel in COMMITTED:
        inc = [[t / "generated" / "fly_safe", scratch / "key"] for t in (base, work)]
        for c in sorted((work / rel).glob("*.c")):
            out.append((f"{rel}/{c.name}", base / rel / c.name, c, *inc))
    for model in models:
        for arith in ariths:
            dirs = [generate(t, model, arith, scratch / side / f"{model}-{arith}")
                    for t, side in ((base, "base"), (work, "work"))]
            for c in sorted(dirs[1].glob("*.c")):
                out.append((f"generate {model} --arith {arith}: {c.name}", dirs[0] / c.name, c, (), ()))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", default="main", help="git revision to compare with (default main)")
    ap.add_argument("--models", default=",".join(DEFAULT_MODELS),
                    help="example models (examples/models/NAME.toml) to generate, comma-separated, or 'none'")
    ap.add_argument("--arith", default="float32,q31")
    args = ap.parse_args(argv)
    models = [] if args.models == "none" else args.models.split(",")
    with tempfile.TemporaryDirectory(prefix="object-identity-") as tmp:
        scratch = Path(tmp)
        (scratch / "key").mkdir()
        (scratch / "key" / KEY_HEADER).write_text(key_header(bytes(32)))   # placeholder: compiles the auth file
        base = export(args.base, scratch / "base-tree")
        failed = 0
        for label, before, after, inc_b, inc_a in pairs(base, ROOT, models, args.arith.split(","), scratch):
            if not before.exists():
                print(f"{label}: new file (no {args.base} version)")
                continue
            for target, same, where in compare_sources(before, after, scratch / "obj" / label.replace(" ", "_")
                                                       .replace("/", "_").replace(":", ""),
                                                       include_before=inc_b, include_after=inc_a,
                                                       defines=[f'TVCFDI_KEY_HEADER="{KEY_HEADER}"']):
                print(f"{label} [{target}]: {'identical object' if same else 'DIFFERS in ' + ', '.join(where)}")
                failed += not same
        print(f"{failed} object(s) differ" if failed else "every object identical")
        return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
