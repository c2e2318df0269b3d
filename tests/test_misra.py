"""MISRA C:2012 over the committed generated C (cppcheck's misra addon): no
finding outside docs/misra/deviations.txt, whose rules are at most 8, each
granted for named files, used, and explained in docs/misra/README.md.

One cppcheck run per program: the float32 FDI with its update and the frames
node (linked together), and the q31 FDI (a separate build), so that
program-wide rules (5.8, 5.9, 8.7) see what is linked together."""
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from sim_harness.verify.transports.auth import key_header, load_key

ROOT = Path(__file__).resolve().parent.parent
DEVIATIONS = ROOT / "docs" / "misra" / "deviations.txt"
README = ROOT / "docs" / "misra" / "README.md"
PROGRAMS = {
    "float32+frames": ["generated/fly_safe", "generated/fly_safe_frames"],
    "q31": ["generated/fly_safe_q31"],
}
MAX_RULES = 8
FINDING = re.compile(r"^(\S+):(-?\d+): (\S+) ", re.M)


@pytest.fixture(scope="module")
def cppcheck():
    exe = shutil.which("cppcheck")
    if exe is None:
        if os.environ.get("CI"):
            pytest.fail("cppcheck is not installed; .ci/run installs it from Debian's packages")
        pytest.skip("cppcheck not installed (apt-get install cppcheck)")
    return exe


def run(cppcheck, files, includes, build_dir, extra=()):
    """cppcheck --addon=misra over ``files`` with the deviation list; (returncode, output)."""
    build_dir.mkdir(parents=True, exist_ok=True)   # the addon's dump files go here, not into generated/
    key_dir = build_dir / "key"                     # tvcfdi_auth.c includes the build's key header
    key_dir.mkdir(exist_ok=True)
    (key_dir / "tvcfdi_key.h").write_text(key_header(load_key()))
    cmd = [cppcheck, "--addon=misra", "--std=c99", "--language=c", "-q", "--error-exitcode=1",
           f"--suppressions-list={DEVIATIONS}", f"--cppcheck-build-dir={build_dir}",
           "--template={file}:{line}: {id} {message}", '-DTVCFDI_KEY_HEADER="tvcfdi_key.h"', *extra]
    cmd += [f"-I{d}" for d in (*includes, key_dir)] + [str(f) for f in files]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    return proc.returncode, proc.stdout + proc.stderr


def program_files(dirs):
    files = sorted(f.relative_to(ROOT) for d in dirs for f in (ROOT / d).iterdir() if f.suffix in (".c", ".h"))
    assert files, f"no generated C in {dirs}"
    return files


def entries():
    """(rule, file glob) of every line of the deviation list."""
    out = []
    for n, line in enumerate(DEVIATIONS.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        m = re.fullmatch(r"misra-c2012-(\d+\.\d+):([^:\s]+)", line)
        assert m, f"{DEVIATIONS.name}:{n}: not 'misra-c2012-R.N:FILE' (a rule and the files it is granted for): {line!r}"
        out.append((m.group(1), m.group(2)))
    return out


@pytest.mark.parametrize("program", sorted(PROGRAMS))
def test_no_misra_finding_outside_the_deviations(cppcheck, program, tmp_path):
    dirs = PROGRAMS[program]
    rc, out = run(cppcheck, program_files(dirs), dirs, tmp_path / "build")
    findings = FINDING.findall(out)
    assert rc == 0 and not findings and not out.strip(), (
        f"MISRA findings in the generated C ({program}); fix the templates or record a deviation "
        f"(docs/misra/README.md):\n{out}")


def test_every_deviation_is_used(cppcheck, tmp_path):
    """A deviation no generated file needs any more is removed, not kept."""
    unused = None
    for k, (program, dirs) in enumerate(sorted(PROGRAMS.items())):
        _, out = run(cppcheck, program_files(dirs), dirs, tmp_path / str(k), ["--enable=information"])
        here = set(re.findall(r"^(\S+):-?\d+: unmatchedSuppression Unmatched suppression: misra-c2012-(\S+)", out, re.M))
        unused = here if unused is None else unused & here
    assert not unused, f"deviations matching no finding in any program: {sorted(unused)}"


def test_deviation_list_is_short_named_and_documented():
    devs = entries()
    rules = sorted({r for r, _ in devs}, key=lambda r: tuple(map(int, r.split("."))))
    assert 0 < len(rules) <= MAX_RULES, f"{len(rules)} deviated rules {rules}: at most {MAX_RULES}"
    for rule, glob in devs:
        assert re.search(r"[A-Za-z0-9_]", glob.replace("*", "")), f"rule {rule}: blanket file pattern {glob!r}"
    readme = README.read_text()
    documented = re.findall(r"^## Rule (\d+\.\d+)\b", readme, re.M)
    assert sorted(documented) == sorted(rules), (
        f"docs/misra/README.md explains rules {sorted(documented)}, deviations.txt lists {rules}")
    for rule, glob in devs:
        section = readme.split(f"## Rule {rule}", 1)[1].split("\n## ", 1)[0]
        assert glob in section, f"README section of rule {rule} does not name its files {glob!r}"


def test_the_check_reports_a_violation_and_honours_the_list(cppcheck, tmp_path):
    """The same command flags a real violation (12.1) while a deviated one
    (15.5 in a tvcfdi_*.c file) is silent: the addon runs and the list applies."""
    src = tmp_path / "probe" / "tvcfdi_frames.c"
    src.parent.mkdir()
    src.write_text("#include <stdint.h>\n"
                   "uint32_t tf_probe(uint32_t a, uint32_t b);\n"
                   "uint32_t tf_probe(uint32_t a, uint32_t b)\n"
                   "{\n"
                   "    if (a == 0u) {\n"
                   "        return 0u;\n"
                   "    }\n"
                   "    return a + b * 2u;\n"
                   "}\n")
    rc, out = run(cppcheck, [src], [], tmp_path / "build")
    assert rc == 1
    assert {(line, rule) for _, line, rule in FINDING.findall(out)} == {("8", "misra-c2012-12.1")}, out
