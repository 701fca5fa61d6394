"""The math layer is usable without ROS: importing it loads no rclpy and no message package."""
import subprocess
import sys

MATH_MODULES = ["model", "schedule", "propagation", "min_time_exact", "time_scaling", "dubins",
                "planner", "rendezvous", "coverage", "plotting"]


def test_math_modules_import_no_ros():
    code = ("import sys\n"
            + "".join(f"import microdubins_ros.{m}\n" for m in MATH_MODULES)
            + "bad = [m for m in sys.modules if m.split('.')[0] in "
              "('rclpy', 'geometry_msgs', 'sensor_msgs', 'std_msgs', 'rosgraph_msgs')]\n"
              "print(','.join(bad))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == ""
