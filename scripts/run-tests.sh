#!/usr/bin/env bash
# Set up the environment if needed, then run every test (DDS stays on loopback).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-env.sh
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
exec timeout "${TEST_TIMEOUT:-1800}" .venv/bin/python -m pytest -q "$@"
