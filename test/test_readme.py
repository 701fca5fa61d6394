"""README's Python snippets run and print what README says they print."""
import pathlib
import re
import subprocess
import sys

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def test_python_snippets_run_and_match_comments():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), re.S)
    assert blocks
    for code in blocks:
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr
        printed = out.stdout.splitlines()
        expected = [line.split("# ", 1)[1].strip() for line in code.splitlines()
                    if line.startswith("print(") and "# " in line]
        lines = [l for l, c in zip(printed, [c for c in code.splitlines() if c.startswith("print(")])
                 if "# " in c]
        for want, got in zip(expected, lines):
            assert got.strip() == want, (want, got)
