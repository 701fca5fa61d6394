#!/usr/bin/env bash
# Build the package the ament way, with colcon from PyPI (colcon-core, colcon-ros in a throwaway
# venv), in a throwaway workspace, and check what it installs: the lib/microdubins_ros/*_node
# executables (and `microdubins`), share/ (package.xml, config/, the ament index marker) and
# the package data. Fails on setuptools' deprecation warnings. Everything lives under one
# mktemp directory, removed at the end. Usage: bash scripts/check-colcon.sh (run by .ci/run).
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$PWD
PY=${PYTHON:-python3}
PKG=microdubins_ros
T=$(mktemp -d "${TMPDIR:-/tmp}/microdubins-colcon.XXXXXX")
trap 'rm -rf "$T"' EXIT
start=$SECONDS
fail() { echo "check-colcon: $*" >&2; exit 1; }

timeout 300 "$PY" -m venv "$T/venv"
timeout 600 "$T/venv/bin/python" -m pip install -q --disable-pip-version-check colcon-core colcon-ros 2>&1 \
  | grep -v "^WARNING: Location" >&2 || true
[ -x "$T/venv/bin/colcon" ] || fail "colcon did not install (see pip output above)"
tools=$SECONDS

# the package's tracked files (a fresh clone: all of them), as src/microdubins_ros
mkdir -p "$T/ws/src/$PKG"
if git -C "$REPO" rev-parse --is-inside-work-tree >/dev/null 2>&1; then
  git -C "$REPO" ls-files -z | (cd "$REPO" && tar --null -T - -cf -) | tar -xf - -C "$T/ws/src/$PKG"
else
  tar -C "$REPO" --exclude=./.venv --exclude=./out --exclude=./.git -cf - . | tar -xf - -C "$T/ws/src/$PKG"
fi
(cd "$T/ws" && timeout 300 "$T/venv/bin/colcon" --log-base "$T/ws/log" build --base-paths src \
   --event-handlers console_direct+ >"$T/build.log" 2>&1) || { cat "$T/build.log" >&2; fail "colcon build failed"; }
if grep -n -i "as data is deprecated\|Package would be ignored" "$T/build.log" >&2; then
  fail "setuptools warns about installing a folder as data (above): list it in setup.py's packages"
fi
grep -i "warning" "$T/build.log" | grep -v "byte-compiling is disabled" | sed 's/^/check-colcon: build log: /' >&2 || true
built=$SECONDS

# what it installed
I="$T/ws/install/$PKG"
SITE=$(echo "$I"/lib/python3*/site-packages)
for exe in simulator_node planner_node recorder_node field_driver_node visualizer_node tracker_bridge_node \
    camera_detector_node microdubins; do
  [ -x "$I/lib/$PKG/$exe" ] || fail "missing executable lib/$PKG/$exe"
done
nodes=$(cd "$I/lib/$PKG" && ls -- *_node | sort | paste -sd' ')
[ "$nodes" = "camera_detector_node field_driver_node planner_node recorder_node simulator_node tracker_bridge_node visualizer_node" ] || fail "lib/$PKG/*_node is '$nodes'"
for f in "share/$PKG/package.xml" "share/ament_index/resource_index/packages/$PKG" "share/$PKG/package.dsv"; do
  [ -f "$I/$f" ] || fail "missing $f"
done
for f in "$REPO"/config/*.yaml; do
  cmp -s "$f" "$I/share/$PKG/config/$(basename "$f")" || fail "share/$PKG/config/$(basename "$f") missing or different"
done
for f in "$REPO/$PKG"/config/*.yaml "$REPO/$PKG"/config/*.xml; do
  cmp -s "$f" "$SITE/$PKG/config/$(basename "$f")" || fail "package data $PKG/config/$(basename "$f") missing or different"
done
# the installed copy is the one that runs (scripts/check_colcon_install.py): every entry point
# loads from the install, with the stack's own environment (.venv: rclpy and the rest)
RUN_PY=${RUN_PYTHON:-$REPO/.venv/bin/python}
if [ -x "$RUN_PY" ]; then
  (cd "$T" && PYTHONPATH="$SITE" AMENT_PREFIX_PATH="$I" timeout 120 "$RUN_PY" \
     "$REPO/scripts/check_colcon_install.py" "$SITE" "$I/lib/$PKG/microdubins" >"$T/run.log" 2>&1) \
    || { cat "$T/run.log" >&2; fail "the installed package does not run"; }
  sed 's/^/check-colcon: /' "$T/run.log"
else
  fail "$RUN_PY missing: run scripts/setup-env.sh first (or set RUN_PYTHON)"
fi
echo "colcon build: ok in $((built - tools)) s (colcon-core + colcon-ros install $((tools - start)) s, checks $((SECONDS - built)) s): lib/$PKG/ $nodes microdubins; share/$PKG/ package.xml, config/ ($(ls "$I/share/$PKG/config" | wc -l) files)"
