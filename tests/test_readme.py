"""The README's Python examples run as written and print what they say they print."""

import contextlib
import io
import re
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def _blocks() -> list[tuple[str, str]]:
    """(code, the output its last print promises in a trailing comment) per block."""
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "the README has Python examples"
    out = []
    for code in blocks:
        promise = re.findall(r"print\(.*\)\s+#\s*(.+)$", code, flags=re.M)
        out.append((code, promise[-1] if promise else ""))
    return out


def test_the_readme_examples_run_and_print_what_they_promise():
    namespace: dict = {}
    for code, promise in _blocks():
        buffer = io.StringIO()
        with contextlib.redirect_stdout(buffer):
            exec(compile(code, str(README), "exec"), namespace)  # noqa: S102
        printed = buffer.getvalue().strip().splitlines()[-1] if promise else ""
        # "..." in a promise stands for the rest of a list.
        expected = promise.split("...")[0].rstrip(", ")
        assert printed.startswith(expected), (printed, promise)
