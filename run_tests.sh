#!/usr/bin/env bash
# Run the whole test suite. First use creates .venv and installs everything (see scripts/bootstrap.sh);
# later runs reinstall nothing. Extra arguments go to pytest (e.g. ./run_tests.sh -k topo_map).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
# shellcheck source=scripts/bootstrap.sh
source "$ROOT/scripts/bootstrap.sh"
# ROS logs and state stay inside the checkout's ignored out/ dir, never in ~/.ros.
export ROS_HOME="${ROS_HOME:-$ROOT/out/ros_home}" ROS_LOG_DIR="${ROS_LOG_DIR:-$ROOT/out/ros_log}"
mkdir -p "$ROS_HOME" "$ROS_LOG_DIR"
cd "$ROOT"
exec python -m pytest "$@"
