#!/usr/bin/env bash
# Set up the environment if needed, then run the main job on the bundled default config.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-env.sh
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
exec timeout "${DEMO_TIMEOUT:-300}" .venv/bin/microdubins demo "$@"
