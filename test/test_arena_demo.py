"""The bundled arena demo (issue 19): three robots through the one passage of a wall, from the
launcher to the verdict, by name from any folder; every robot on its target, none through the wall."""
from __future__ import annotations

import re

import pytest

from helpers import microdubins

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_the_passage_demo_takes_three_robots_through_the_wall():
    r = microdubins("demo", "--config", "arena_passage", "--no-record", timeout=300)  # a bundled config by name
    assert r.returncode == 0, (r.stdout, r.stderr[-3000:])
    assert "state arrived" in r.stdout, r.stdout
    errors = [float(e) for e in re.findall(r"final error ([0-9.e+-]+) m at target", r.stdout)]
    assert len(errors) == 3 and max(errors) < 1e-3, r.stdout
    assert "touched" not in r.stderr and "Traceback" not in r.stderr  # no robot met the wall
