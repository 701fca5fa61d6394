"""Not collected by the suite: the inner test run that test_test_run_cleanup kills.

It starts the default stack (launcher and its nodes), writes this run's token and the
launcher's pid to ``$MICRODUBINS_CLEANUP_MARK``, and waits to be killed.
"""
import json
import os
import time

import pytest

from reaper import VARIABLE


@pytest.mark.ros
def test_stack_waits_to_be_killed(launch):
    stack, _client = launch()
    mark = os.environ["MICRODUBINS_CLEANUP_MARK"]
    with open(mark + ".tmp", "w") as f:
        json.dump({"token": os.environ[VARIABLE], "launcher": stack.proc.pid}, f)
    os.replace(mark + ".tmp", mark)
    time.sleep(300)
