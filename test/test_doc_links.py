"""Every relative link of README.md and docs/*.md reaches a file, every ``#anchor`` a heading.

Anchors are GitHub's heading slugs: the heading's text as rendered (code spans and links
reduced to their text), lower-cased, every character other than a letter, digit, ``_``, ``-``
or space dropped, spaces turned into ``-``; a repeated slug gets ``-1``, ``-2``, ...  Links in
code blocks and code spans are not links.  ROS-free and fast.
"""
from __future__ import annotations

import pathlib
import re
from functools import cache

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCUMENTS = [README, *sorted((ROOT / "docs").glob("*.md"))]
README_MAX_LINES = 200

FENCE = re.compile(r"^(```|~~~)")
LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
CODE_SPAN = re.compile(r"(`+)(.+?)\1")


def prose_lines(path: pathlib.Path) -> list[tuple[int, str]]:
    """(line number, text) of the lines outside fenced code blocks, code spans removed."""
    out, fenced = [], False
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if FENCE.match(line.lstrip()):
            fenced = not fenced
            continue
        if not fenced:
            out.append((number, CODE_SPAN.sub("", line)))
    return out


def slug(heading: str) -> str:
    """GitHub's anchor for a heading's text."""
    text = CODE_SPAN.sub(lambda m: m.group(2), heading)
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", text)     # links and images: their text
    text = re.sub(r"<[^>]+>", "", text)                          # inline HTML
    text = text.strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)                         # \w: letters, digits, _
    return text.replace(" ", "-")


@cache
def anchors(path: pathlib.Path) -> frozenset[str]:
    """Every anchor of a Markdown file's headings (ATX headings outside code blocks)."""
    seen: dict[str, int] = {}
    found = set()
    fenced = False
    for line in path.read_text(encoding="utf-8").splitlines():
        if FENCE.match(line.lstrip()):
            fenced = not fenced
            continue
        m = None if fenced else re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if m:
            base = slug(m.group(1))
            n = seen.get(base, 0)
            seen[base] = n + 1
            found.add(base if n == 0 else f"{base}-{n}")
    return frozenset(found)


def links(path: pathlib.Path) -> list[tuple[int, str]]:
    return [(number, target) for number, line in prose_lines(path) for target in LINK.findall(line)]


def broken(path: pathlib.Path) -> list[str]:
    problems = []
    for number, target in links(path):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I):      # http:, https:, mailto:, ...
            continue
        file_part, _, anchor = target.partition("#")
        dest = (path.parent / file_part).resolve() if file_part else path
        where = f"{path.relative_to(ROOT)}:{number}: {target}"
        if not dest.exists():
            problems.append(f"{where}: no file {dest.relative_to(ROOT) if dest.is_relative_to(ROOT) else dest}")
        elif anchor:
            if dest.suffix != ".md":
                problems.append(f"{where}: an anchor into a file that is not Markdown")
            elif anchor not in anchors(dest):
                problems.append(f"{where}: no heading with anchor #{anchor} in {dest.relative_to(ROOT)}")
    return problems


@pytest.mark.parametrize("path", DOCUMENTS, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_and_anchors_resolve(path):
    problems = broken(path)
    assert not problems, "\n".join(problems)


def test_readme_is_short():
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines; the reference belongs in docs/"


def test_slugs_follow_github():
    assert slug("Python API (no ROS needed)") == "python-api-no-ros-needed"
    assert slug("Tracker bridge (node `tracker_bridge`, `microdubins_ros/nodes/tracker_bridge.py`)") == \
        "tracker-bridge-node-tracker_bridge-microdubins_rosnodestracker_bridgepy"
    assert (slug("Goal trials on a simulated rig (issue 11, targets)")
            == "goal-trials-on-a-simulated-rig-issue-11-targets")
    assert slug("Field driver (issue 11, part 4)") == "field-driver-issue-11-part-4"
    assert slug("Simulator & planner") == "simulator--planner"


def test_the_checker_sees_broken_links(tmp_path):
    doc = tmp_path / "a.md"
    (tmp_path / "b.md").write_text("# Title\n\n## Behaviour\n\n## Behaviour\n", encoding="utf-8")
    doc.write_text("# A\n\n[ok](b.md#behaviour-1) [self](#a) [web](https://example.org/x#y)\n"
                   "[gone](c.md) [bad](b.md#nothing) `[code](nowhere.md)`\n"
                   "```\n[fenced](nowhere.md)\n```\n", encoding="utf-8")
    global ROOT
    saved, ROOT = ROOT, tmp_path
    try:
        problems = broken(doc)
    finally:
        ROOT = saved
    assert len(problems) == 2, problems
    assert "no file c.md" in problems[0] and "#nothing" in problems[1]
