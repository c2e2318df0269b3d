"""Coverage-guided fuzzing (libFuzzer, clang, ASan/UBSan) of the generated
C decoders and the node, bounded: at least 10^5 inputs, under ~60 s."""
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from sim_harness.verify.transports.auth import key_header, load_key
from sim_harness.verify.transports.node_build import FDI_DIR, FRAMES_DIR

FUZZ = Path(__file__).resolve().parent / "fuzz" / "fuzz_decoders.c"


@pytest.mark.skipif(shutil.which("clang") is None, reason="needs clang (.ci/run installs it)")
def test_libfuzzer_finds_nothing_in_200k_inputs(tmp_path):
    exe = tmp_path / "fuzz_decoders"
    srcs = [FRAMES_DIR / "tvcfdi_frames.c", FRAMES_DIR / "tvcfdi_node.c", FRAMES_DIR / "tvcfdi_auth.c",
            FDI_DIR / "fdi_fly_safe.c", FDI_DIR / "fdi_fly_safe_update.c", FUZZ]
    (tmp_path / "tvcfdi_key.h").write_text(key_header(load_key()))     # the test key, outside the repository
    subprocess.run(["clang", "-std=c99", "-g", "-O1", "-ffp-contract=off",
                    "-fsanitize=fuzzer,address,undefined", "-fno-sanitize-recover=all",
                    '-DTVCFDI_KEY_HEADER="tvcfdi_key.h"', "-I", str(tmp_path),
                    "-I", str(FRAMES_DIR), "-I", str(FDI_DIR), "-o", str(exe), *map(str, srcs), "-lm"],
                   check=True)
    proc = subprocess.run([str(exe), "-runs=500000", "-max_total_time=50", "-max_len=300", "-seed=1"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    runs = int(re.findall(r"Done (\d+) runs", proc.stderr)[-1])
    print(f"libFuzzer: {runs} inputs, no finding")
    assert runs >= 100000
