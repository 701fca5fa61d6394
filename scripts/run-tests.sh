#!/usr/bin/env bash
# Set up the environment if needed, then run every test (DDS stays on loopback), on two
# pytest-xdist workers (each test file on one worker, each worker in its own ROS domain).
# Arguments go to pytest: -m "not ros" (the ROS-free tier), a file, -n 0 (one process), ...
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-env.sh
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
exec timeout "${TEST_TIMEOUT:-1800}" .venv/bin/python -m pytest -q -n "${TEST_WORKERS:-2}" --dist loadfile "$@"
