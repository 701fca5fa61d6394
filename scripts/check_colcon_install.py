"""Check that a colcon install of microdubins_ros is the copy that runs (used by check-colcon.sh).

    PYTHONPATH=SITE AMENT_PREFIX_PATH=PREFIX .venv/bin/python scripts/check_colcon_install.py SITE SCRIPT

Run with the stack's own environment (.venv: rclpy and the rest) and the install's
site-packages ``SITE`` on PYTHONPATH.  .venv has the work tree installed in editable mode: its
import hook is taken out first, so that nothing can come from the work tree.  Then every
console-script entry point must load from ``SITE``, and the installed ``microdubins`` script
``SCRIPT`` must print its usage for ``--help``, and the Fast DDS loopback profile must be
package data of ``SITE``.
"""
import contextlib
import importlib.metadata as md
import io
import runpy
import sys

site, script = sys.argv[1:3]
sys.meta_path[:] = [f for f in sys.meta_path if "__editable__" not in getattr(f, "__module__", "")]
sys.path_hooks[:] = [h for h in sys.path_hooks if "__editable__" not in getattr(h, "__module__", "")]
sys.path_importer_cache.clear()

import microdubins_ros  # noqa: E402

assert microdubins_ros.__file__.startswith(site), f"microdubins_ros imported from {microdubins_ros.__file__}"
eps = [e for e in md.distribution("microdubins_ros").entry_points if e.group == "console_scripts"]
assert sorted(e.name for e in eps) == ["camera_detector_node", "field_driver_node", "microdubins", "planner_node",
                                       "recorder_node", "simulator_node", "tracker_bridge_node",
                                       "visualizer_node"], eps
for e in eps:
    fn = e.load()
    where = sys.modules[fn.__module__].__file__
    assert callable(fn) and where.startswith(site), f"{e.name}: {fn.__module__} from {where}"
sys.argv = [script, "--help"]
out = io.StringIO()
try:
    with contextlib.redirect_stdout(out):
        runpy.run_path(script, run_name="__main__")
except SystemExit as stop:
    assert stop.code in (0, None), f"{script} --help exited with {stop.code}"
assert "usage" in out.getvalue().lower(), out.getvalue()[:500]
from microdubins_ros.core import transport  # noqa: E402

profile = transport.loopback_profile()   # package data the launcher points Fast DDS at
assert profile is not None and str(profile).startswith(site), f"loopback profile: {profile}"
print(f"entry points load from {site}; {script} --help prints its usage; {profile.name} installed")
