#!/usr/bin/env bash
# The main job: headless replay of the S30 lab demo through the full ROS 2 stack (map server,
# two STAGE planners, sim_bridge over DDS). First use creates .venv and installs everything.
# Extra arguments go to the replay (./run_demo.sh --help).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
# shellcheck source=scripts/bootstrap.sh
source "$ROOT/scripts/bootstrap.sh"
export ROS_HOME="${ROS_HOME:-$ROOT/out/ros_home}" ROS_LOG_DIR="${ROS_LOG_DIR:-$ROOT/out/ros_log}"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-42}"
mkdir -p "$ROS_HOME" "$ROS_LOG_DIR"
cd "$ROOT"
exec python -m stage_planner.demo.lab_demo "$@"
