#!/usr/bin/env bash
# Records a ROS graph started by hand into a rosbag2 bag (metadata.yaml + MCAP).
#
# usage: scripts/record.sh [--scenario FILE] [--topics T...] [--all] [--output DIR]
#                          [--log-time stamp|receive] [--flush-period S] [--compression none|lz4]
#                          [--ros-args -p NAME:=VALUE ...]
#   --scenario FILE   record every stack topic of the scenario's robots (and store the file)
#   --topics T...     record these topics
#   --all             record every topic that appears in the graph (the default if none of
#                     --scenario/--topics/--ros-args is given)
#   --output DIR      bag directory (default: bags/<scenario or "recording">-<YYYYmmdd-HHMMSS>)
# Stop with Ctrl-C (or SIGTERM): the bag is closed and the counts per topic are printed.
# A recorder killed with SIGKILL leaves a bag that scripts/bag_repair.sh makes whole.
# See docs/recording.md.
set -euo pipefail
source "$(dirname "$0")/env.sh"
for arg in "$@"; do
  case "$arg" in
    -h|--help) awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"; exit 0 ;;
    --ros-args) break ;;
  esac
done
selected=false
for arg in "$@"; do
  case "$arg" in
    --scenario|--topics|--all|--ros-args) selected=true ;;
  esac
done
if $selected; then
  exec python -m formation_ctrl.recording.recorder_node "$@"
fi
exec python -m formation_ctrl.recording.recorder_node --all "$@"
