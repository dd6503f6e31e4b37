#!/usr/bin/env bash
# Republishes a recorded bag into the live ROS graph, original timing (--help; docs/recording.md).
set -euo pipefail
source "$(dirname "$0")/env.sh"
exec python -m formation_ctrl.recording.replay_node "$@"
