"""The one node entry point: a bad configuration is one FATAL line and exit 2; start-up-only
parameters are read-only at runtime (setting one is refused, not silently ignored; the live ones:
test_live_parameters)."""
from __future__ import annotations

import subprocess
import sys
import time

import pytest
import rclpy
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.context import Context
from rclpy.node import Node

from microdubins_ros.nodes.client import spin_in_background

pytestmark = pytest.mark.ros


@pytest.mark.parametrize("module, args, says", [
    ("simulator", ["-p", "robot_radius:=[-1.0]"], "robot_radius and robot_charge_to_mass must be > 0"),
    ("simulator", ["-p", "robot_names:=[a, a]"], "robot_names must be unique"),
    ("planner", ["-p", "use_sim_time:=true", "-p", "active_robot:=nobody"], "active_robot: unknown robot 'nobody'"),
    ("recorder", ["-p", "compression:=bzip2", "-p", "all:=true", "-p", "output:=/tmp/microdubins-never"],
     "compression"),
])
def test_bad_configuration_is_one_fatal_line_and_exit_2(module, args, says):
    out = subprocess.run([sys.executable, "-m", f"microdubins_ros.nodes.{module}", "--ros-args", *args],
                         capture_output=True, text=True, timeout=60)
    lines = [line for line in (out.stdout + out.stderr).splitlines() if line.strip()]
    assert out.returncode == 2, out
    assert len(lines) == 1 and "FATAL" in lines[0] and f"[{module}]" in lines[0], lines
    assert says in lines[0], lines


def test_start_up_parameters_are_read_only_at_runtime():
    proc = subprocess.Popen([sys.executable, "-m", "microdubins_ros.nodes.simulator"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ctx = Context()
    rclpy.init(context=ctx, args=[])
    node = Node("test_read_only", context=ctx)
    executor = rclpy.executors.SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    thread = spin_in_background(executor, ctx)
    try:
        cli = node.create_client(SetParameters, "/simulator/set_parameters")
        assert cli.wait_for_service(timeout_sec=20.0)
        value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=5.0)
        future = cli.call_async(SetParameters.Request(parameters=[ParameterMsg(name="start_time", value=value)]))
        deadline = time.monotonic() + 10.0
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        result = future.result().results[0]
        assert not result.successful and "read-only" in result.reason
    finally:
        rclpy.try_shutdown(context=ctx)
        thread.join(5.0)
        proc.terminate()
        proc.wait(10)
