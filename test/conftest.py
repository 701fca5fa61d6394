"""Test-run environment: DDS on loopback and a private ROS domain for this run; shared fixtures.

The environment is set at import time so that every process a test starts inherits it.  The
domain comes from this process id, so parallel or leftover runs never share a domain.
"""
import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("MICRODUBINS_TEST_DOMAIN", str(1 + os.getpid() % 100))
os.environ["ROS_DOMAIN_ID"] = os.environ["MICRODUBINS_TEST_DOMAIN"]
os.environ.pop("ROS_LOCALHOST_ONLY", None)  # deprecated in Jazzy; the range variable rules

from contextlib import ExitStack  # noqa: E402

import pytest  # noqa: E402

from helpers import Processes, ready_stack, stack_config  # noqa: E402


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
