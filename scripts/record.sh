#!/usr/bin/env bash
# Records a ROS graph started by hand into a rosbag2 bag (options: --help; docs/recording.md).
set -euo pipefail
source "$(dirname "$0")/env.sh"
selected=false
for arg in "$@"; do
  case "$arg" in
    --scenario|--topics|--all|--ros-args) selected=true ;;
  esac
done
$selected || set -- --all "$@"
exec python -m formation_ctrl.recording.recorder_node "$@"
