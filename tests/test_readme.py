"""The README quickstart is two commands, and CI runs the second one."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def quickstart():
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Quickstart\s+```sh\n(.*?)```", text, re.S).group(1)
    return [line for line in block.splitlines() if line.strip()]


def test_quickstart_has_exactly_two_commands():
    assert len(quickstart()) == 2


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert quickstart()[1] in ci
