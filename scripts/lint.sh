#!/usr/bin/env bash
# Lint and type checks (run by .ci/run): ruff over the package, tests, benchmarks and scripts;
# mypy --strict on the ROS-free layers (core/, bag/) and mypy on the whole package.
# Settings: ruff.toml and the [mypy] sections of setup.cfg.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-env.sh
timeout 300 .venv/bin/ruff check microdubins_ros test bench scripts
timeout 600 .venv/bin/mypy --strict microdubins_ros/core microdubins_ros/bag
timeout 600 .venv/bin/mypy microdubins_ros
