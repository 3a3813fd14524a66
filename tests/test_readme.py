"""The README's Python examples run and print what the README says they print."""

from __future__ import annotations

import contextlib
import io
import re

from conftest import REPO


def _python_blocks() -> list[str]:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_readme_has_an_api_example_of_at_most_a_dozen_lines():
    blocks = _python_blocks()
    assert blocks, "README.md has no ```python example"
    assert len(blocks[0].strip().splitlines()) <= 12


def test_readme_python_examples_run_and_match_their_comments():
    for block in _python_blocks():
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            exec(compile(block, "README.md", "exec"), {})
        printed = out.getvalue().splitlines()
        expected = [m.group(1).split(":")[0].strip()
                    for m in re.finditer(r"^print\(.*?\)\s*#\s*(.*)$", block, flags=re.M)]
        assert len(printed) == len(expected)
        for got, want in zip(printed, expected):
            assert " ".join(got.split()) == " ".join(want.split()), (got, want)


def test_readme_commands_match_ci():
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    ci = (REPO / ".ci" / "run").read_text(encoding="utf-8")
    test_command = [line for line in ci.splitlines()
                    if "pytest" in line and not line.startswith("#")]
    assert len(test_command) == 1 and test_command[0].strip() in readme
