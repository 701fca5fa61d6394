"""Bad input to the ``microdubins`` command: one line on stderr, no traceback, no warning, exit 2.

Unwritable or folder plot paths are refused before planning (plan, rendezvous, plot); negative
numbers in any float spelling are values, not options; far or huge coordinates give one
readable line instead of overflow warnings and absurd numbers; counts, rates and durations
out of range are refused.
"""
from __future__ import annotations

import io
import os
import subprocess
import sys
import traceback
import warnings
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest
from geometry_msgs.msg import Pose, PoseArray
from rclpy.serialization import serialize_message

from microdubins_ros import cli
from microdubins_ros.bag.writer import BagWriter

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parent.parent
PAPER_GOAL = ("plan", "--start", "0", "0", "0", "--goal", "4", "4", "--p", "3")
PAPER_PAIR = ("rendezvous", "--robot", "0", "0", "0", "--robot", "7", "0", "1.0471976", "--p", "3")


def microdubins(*args: str) -> subprocess.CompletedProcess[str]:
    """Run ``microdubins ARGS`` to completion: in this process (``cli.main``, what the console
    script calls; warnings are recorded into stderr), or as ``python -m microdubins_ros.cli`` for
    the commands that join the ROS graph."""
    if args[0] in ("goal",):
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        return subprocess.run([sys.executable, "-m", "microdubins_ros.cli", *args], cwd=ROOT, env=env,
                              capture_output=True, text=True, timeout=60)
    out, err = io.StringIO(), io.StringIO()
    with warnings.catch_warnings(record=True) as caught, redirect_stdout(out), redirect_stderr(err):
        warnings.simplefilter("always")
        try:
            code = cli.main(list(args))
        except SystemExit as exc:  # argparse's usage errors
            code = exc.code if isinstance(exc.code, int) else 1
        except BaseException:  # what a user would see as a traceback
            err.write(traceback.format_exc())
            code = 1
    for w in caught:
        err.write(warnings.formatwarning(w.message, w.category, w.filename, w.lineno))
    return subprocess.CompletedProcess(list(args), code, out.getvalue(), err.getvalue())


def one_line(out: subprocess.CompletedProcess[str], status: int = 2) -> str:
    """The single stderr line of a run that exited with ``status`` (no traceback, no warning)."""
    lines = out.stderr.splitlines()
    assert out.returncode == status and len(lines) == 1, (out.returncode, out.stderr)
    assert "Traceback" not in out.stderr and "Warning" not in out.stderr + out.stdout
    return lines[0]


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small recorded run: one robot moving along x on /robots/poses."""
    folder = tmp_path_factory.mktemp("plot") / "run"
    with BagWriter(folder) as writer:
        poses = writer.add_topic("/robots/poses", "geometry_msgs/msg/PoseArray")
        for i in range(5):
            msg = PoseArray(poses=[Pose()])
            msg.poses[0].position.x = float(i)
            stamp = 1_700_000_000_000_000_000 + i * 10_000_000
            writer.write(poses, serialize_message(msg), stamp, stamp)
    return folder


# ---- 10: the plot path is checked before anything is planned or read ---------------------

@pytest.mark.parametrize("argv", [(*PAPER_GOAL, "--plot"), (*PAPER_PAIR, "--plot"), ("plot", "BAG", "-o")],
                         ids=["plan", "rendezvous", "plot"])
def test_an_unwritable_plot_path_is_one_line(argv: tuple[str, ...], bag: Path) -> None:
    line = one_line(microdubins(*[str(bag) if a == "BAG" else a for a in argv], "/proc/x.png"))
    assert "cannot write '/proc/x.png'" in line, line


@pytest.mark.parametrize("argv", [(*PAPER_GOAL, "--plot"), (*PAPER_PAIR, "--plot"), ("plot", "BAG", "-o")],
                         ids=["plan", "rendezvous", "plot"])
def test_a_folder_as_plot_path_is_refused(argv: tuple[str, ...], bag: Path, tmp_path: Path) -> None:
    folder = tmp_path / "pictures"
    folder.mkdir()
    line = one_line(microdubins(*[str(bag) if a == "BAG" else a for a in argv], str(folder)))
    assert "is a folder" in line and str(folder) in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pictures"]   # no pictures.png beside it
    assert list(folder.iterdir()) == []


def test_a_missing_plot_folder_is_refused_before_planning(tmp_path: Path) -> None:
    line = one_line(microdubins(*PAPER_GOAL, "--plot", str(tmp_path / "nowhere" / "x.png")))
    assert "does not exist" in line, line


def test_a_writable_plot_path_still_works(tmp_path: Path) -> None:
    out = microdubins(*PAPER_GOAL, "--plot", str(tmp_path / "x.png"))
    assert out.returncode == 0 and (tmp_path / "x.png").stat().st_size > 0, out.stderr


# ---- 11: negative numbers in any float spelling -----------------------------------------

@pytest.mark.parametrize("argv", [
    ("plan", "--start", "0", "0", "0", "--goal", "-1e1", "4"),
    ("plan", "--start", "-1.5e-2", "-0", "-.5", "--goal", "-.5", "4E0"),
    ("rendezvous", "--robot", "-1e0", "0", "0", "--robot", "6e0", "-0.0", "1.0471976", "--p", "3"),
])
def test_negative_numbers_in_float_spelling_are_values(argv: tuple[str, ...]) -> None:
    out = microdubins(*argv)
    assert out.returncode == 0 and out.stderr == "", out.stderr
    assert out.stdout.startswith("T = "), out.stdout


def test_goal_takes_negative_exponents() -> None:
    line = one_line(microdubins("goal", "-1e1", "-4.5e-1", "--timeout", "0.5"), status=1)
    assert line == "microdubins goal: no planner/simulator found"   # parsed; no stack running


@pytest.mark.parametrize("argv", [("plan", "--start", "0", "0", "0", "--goal", "-inf", "4"),
                                  ("plan", "--start", "-nan", "0", "0", "--goal", "4", "4"),
                                  ("rendezvous", "--robot", "0", "0", "-inf", "--robot", "7", "0", "0"),
                                  ("goal", "-inf", "4")])
def test_minus_infinity_and_nan_are_not_finite(argv: tuple[str, ...]) -> None:
    assert "must be finite" in one_line(microdubins(*argv))


# ---- 12: far and huge numbers; counts, rates and durations -------------------------------

def test_a_goal_out_of_reach_of_p_names_the_smallest_p_that_reaches_it() -> None:
    out = microdubins("plan", "--start", "0", "0", "0", "--goal", "60", "0", "--p", "3")
    assert out.returncode == 1 and out.stderr == "", out
    assert out.stdout.strip().splitlines() == [
        "goal out of reach with p = 3 (at most 5 switches); the smallest p that reaches it is 15"], out.stdout


@pytest.mark.parametrize("argv, words", [
    (("plan", "--start", "0", "0", "0", "--goal", "1e308", "1e308"),
     "goal is 1.41e+308 m away: beyond reach for any switch budget"),
    (("plan", "--start", "-1e308", "0", "0", "--goal", "1e308", "0"),
     "goal is more than 1.8e+308 m away"),
    (("plan", "--start", "0", "0", "0", "--goal", "4", "4", "--radius", "1e-300"),
     "goal is 5.66 m away: beyond reach for any switch budget"),
    (("rendezvous", "--robot", "0", "0", "0", "--robot", "1e308", "0", "1"),
     "robots 1 and 2 are 1e+308 m apart: beyond reach"),
    (("rendezvous", "--robot", "-1e308", "0", "0", "--robot", "0", "0", "0", "--robot", "1e308", "0", "1"),
     "robots 1 and 3 are more than 1.8e+308 m apart"),
    (("plan", "--start", "1e300", "0", "0", "--goal", "1e300", "1e-10", "--radius", "1e-10"),
     "out of floating-point range"),
    (("plan", "--start", "0", "0", "0", "--goal", "4", "4", "--field", "1e308", "--charge-to-mass", "1e308"),
     "turn rate (q/m)|B| = 1e+308 * 1e+308 rad/s is out of floating-point range"),
])
def test_huge_coordinates_give_one_readable_line(argv: tuple[str, ...], words: str) -> None:
    out = microdubins(*argv)
    line = one_line(out)
    assert words in line and len(line) < 200, line
    assert out.stdout == ""


@pytest.mark.parametrize("argv, words", [
    (("echo", "/robots/poses", "--max-items", "-5", "--wait", "0.1"), "--max-items: must be >= 0"),
    (("echo", "/robots/poses", "--max-items", "1.5"), "--max-items: not a whole number"),
    (("replay", "BAG", "-r", "-1e0"), "--rate: must be > 0"),
    (("replay", "BAG", "-r", "1e-320"), "--rate must be at least 1e-09"),
    (("replay", "BAG", "--clock", "1e-300"), "--clock rate must be at least 1e-09 Hz"),
    (("replay", "BAG", "--clock", "-4e1"), "--clock: must be > 0"),
    (("replay", "BAG", "--start-offset", "1e300"), "--start-offset: must be from 0 to 1e+09 s"),
    (("replay", "BAG", "--delay", "1e300"), "--delay: must be from 0 to 1e+09 s"),
    (("replay", "BAG", "--wait-timeout", "nan"), "--wait-timeout: must be finite"),
    (("replay", "BAG", "--discovery-wait", "-1"), "--discovery-wait: must be from 0"),
    (("replay", "BAG", "--realtime-priority", "-1"), "--realtime-priority: must be >= 0"),
])
def test_counts_rates_and_durations_out_of_range(argv: tuple[str, ...], words: str, bag: Path) -> None:
    assert words in one_line(microdubins(*[str(bag) if a == "BAG" else a for a in argv]))
