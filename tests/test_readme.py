"""The README introduces: its Python examples run alone and print what they promise."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
MAX_LINES = 250
# Phrases of a work log, not of an introduction (the README speaks of the project).
LOG_PHRASES = re.compile(r"\b(this stop|last stop|previous stop|I (left|have|did|ran|made|tried)"
                         r"|the issue's|[0-9a-f]{7,40}\b(?=`))", re.I)


def _blocks() -> list[tuple[str, str]]:
    """(code, the output its last print promises in a trailing comment) per block."""
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    out = []
    for code in blocks:
        promise = re.findall(r"print\(.*\)\s+#\s*(.+)$", code, flags=re.M)
        out.append((code, promise[-1] if promise else ""))
    return out


def test_the_readme_is_short_and_has_examples():
    lines = README.read_text().splitlines()
    assert len(lines) <= MAX_LINES, len(lines)
    assert len(_blocks()) == 3


def test_the_readme_speaks_of_the_project_not_of_the_work():
    found = [m.group(0) for m in LOG_PHRASES.finditer(README.read_text())]
    assert not found, found


@pytest.mark.parametrize("index", range(3))
def test_each_readme_example_runs_alone_and_prints_what_it_promises(index):
    code, promise = _blocks()[index]
    env = {**os.environ, "MUJOCO_GL": "egl"}
    env.pop("DISPLAY", None)
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    printed = run.stdout.strip().splitlines()[-1]
    # "..." in a promise stands for the rest of a list.
    expected = promise.split("...")[0].rstrip(", ")
    assert expected and printed.startswith(expected), (printed, promise)
