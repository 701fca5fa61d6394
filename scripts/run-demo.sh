#!/usr/bin/env bash
# Set up the environment if needed, then run the main job on the bundled default config.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-env.sh
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
mkdir -p out
exec timeout "${DEMO_TIMEOUT:-300}" .venv/bin/microdubins plan --start 0 0 0 --goal 4 4 --p 3 --plot out/plan.png "$@"
