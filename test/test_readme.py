"""The ```python blocks of README.md and docs/planners.md run and print what their comments say.

Every ``print(...)  # expected`` line must print exactly ``expected``; ```py blocks are
skeletons and are not run.
"""
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", ROOT / "docs" / "planners.md"]


def blocks(path: pathlib.Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(encoding="utf-8"), re.S)


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.name)
def test_python_blocks_run_and_print_what_they_say(path):
    found = blocks(path)
    assert found, f"no ```python block in {path.name}"
    for code in found:
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
        assert out.returncode == 0, out.stderr
        prints = [line for line in code.splitlines() if line.startswith("print(")]
        printed = out.stdout.splitlines()
        assert len(printed) == len(prints), (prints, printed)  # one line per print: nothing missing
        for statement, got in zip(prints, printed, strict=True):
            if "  # " in statement:
                assert got.strip() == statement.split("  # ", 1)[1].strip(), statement
