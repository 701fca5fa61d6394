"""Test-run environment, tiers and clean-up; shared fixtures.

* DDS on loopback and a private ROS domain per pytest process (each pytest-xdist worker gets
  its own), set at import time so that every process a test starts inherits them.
* Tiers (markers in setup.cfg): ``ros`` — the test starts ROS processes or contexts; ``slow`` —
  it takes more than 5 s.  A test not marked ``ros`` runs with ROS disabled (an in-process
  ``rclpy`` context fails the test; a child's ``rclpy.init`` exits naming the marker), so the
  ``-m "not ros"`` tier cannot start ROS by mistake.
* Clean-up: every child carries this run's token; ``reaper.py`` stops whatever still carries it
  once this process exits, however it exits (SIGKILL and CI time limits included).
"""
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_LOCALHOST_ONLY", None)  # deprecated in Jazzy; the range variable rules
os.environ.setdefault("MICRODUBINS_TEST_DOMAIN", str(1 + os.getpid() % 100))


def _domain() -> str:
    """The run's domain; pytest-xdist workers spread over 1..100 so that no two share one."""
    base = int(os.environ["MICRODUBINS_TEST_DOMAIN"])
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    if not worker.startswith("gw"):
        return str(base)
    count = max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))
    return str((base - 1 + int(worker[2:]) * (100 // count)) % 100 + 1)


os.environ["ROS_DOMAIN_ID"] = _domain()

from reaper import VARIABLE as RUN_VARIABLE  # noqa: E402

RUN_TOKEN = f"{os.getpid()}.{time.time_ns()}"
os.environ[RUN_VARIABLE] = RUN_TOKEN
# The reaper holds the read end of a pipe whose write end only this process has (os.pipe fds
# are not inherited by children): its end of file is this process's exit, however it happens.
_reaper_read, _reaper_write = os.pipe()
_reaper = subprocess.Popen([sys.executable, str(Path(__file__).with_name("reaper.py")), RUN_TOKEN],
                           stdin=_reaper_read, start_new_session=True, close_fds=True)
os.close(_reaper_read)

from contextlib import ExitStack  # noqa: E402

import pytest  # noqa: E402

from helpers import Processes, ready_stack, stack_config  # noqa: E402

NO_RMW = "rmw_disabled_for_tests_not_marked_ros"
SLOW_S = 5.0


@pytest.fixture(autouse=True)
def _ros_only_when_marked(request, monkeypatch):
    """Without the ``ros`` marker: no rclpy context here, and none in any child."""
    if request.node.get_closest_marker("ros") is not None:
        yield
        return
    import rclpy.context

    def refuse(*_args, **_kwargs):
        pytest.fail(f"{request.node.nodeid} starts a ROS context: mark it @pytest.mark.ros", pytrace=False)

    monkeypatch.setattr(rclpy.context.Context, "init", refuse)
    monkeypatch.setenv("RMW_IMPLEMENTATION", NO_RMW)
    yield


#: The DDS variables a command run in-process sets for its rclpy (``tool_args.ros_env``: the
#: loopback profile, the range read as SYSTEM_DEFAULT), and their values for this run.
DDS_VARIABLES = ("ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
DDS_BASELINE = {name: os.environ.get(name) for name in DDS_VARIABLES}


def _dds_baseline() -> None:
    for name, value in DDS_BASELINE.items():
        if value is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = value


@pytest.fixture(autouse=True)
def _environment_restored():
    """Each test starts with this run's DDS variables and ends with the environment it began
    with: a command run in-process (``cli.main``, a module fixture's ``demo.run``) sets them
    for its own rclpy, and they must not leak into another test's nodes or children."""
    _dds_baseline()
    saved = dict(os.environ)
    yield
    if os.environ != saved:
        os.environ.clear()
        os.environ.update(saved)


_unmarked_slow: list[tuple[str, float]] = []


def pytest_runtest_logreport(report):
    """Note the tests that ran longer than ``SLOW_S`` without the ``slow`` marker (reports reach
    the controlling process from pytest-xdist workers too)."""
    if report.when == "call" and report.duration > SLOW_S and "slow" not in report.keywords:
        _unmarked_slow.append((report.nodeid, report.duration))


def pytest_terminal_summary(terminalreporter):
    if _unmarked_slow:
        terminalreporter.write_sep("-", f"over {SLOW_S:.0f} s without the slow marker")
        for nodeid, took in sorted(_unmarked_slow, key=lambda t: -t[1]):
            terminalreporter.write_line(f"{took:6.1f} s  {nodeid}")


@pytest.fixture
def procs():
    """``Processes`` for this test: whatever the test starts is killed at its end."""
    with Processes() as started:
        yield started


@pytest.fixture
def launch(tmp_path):
    """``launch(config=None, client="test_client", **env) -> (stack, client)``: start the stack
    (default: ``stack_config()``) in ``tmp_path`` once it answers; stopped at the test's end."""
    with ExitStack() as running:
        def start(config=None, client="test_client", **env):
            return running.enter_context(ready_stack(config or stack_config(), tmp_path, client, **env))
        yield start
