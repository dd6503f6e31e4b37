#!/usr/bin/env bash
# Republishes a recorded bag into the live ROS graph from the serialized bytes, with the
# original timing.
#
# usage: scripts/replay.sh BAG [--rate R] [--loop] [--topics T...] [--start-offset S] [--clock]
#                          [--clock-rate HZ] [--wait-for-subscribers N] [--wait-timeout S]
#                          [--quiet]
#   --rate R                  speed factor (default 1; 0 = as fast as possible)
#   --loop                    start again at the end (until Ctrl-C)
#   --topics T...             replay only these topics
#   --start-offset S          skip the first S seconds of the bag
#   --clock                   publish /clock from the log times (the recorded /clock is dropped)
#   --wait-for-subscribers N  start once every replayed topic has N subscribers ...
#   --wait-timeout S          ... or after S seconds (default 10)
# See docs/recording.md.
set -euo pipefail
source "$(dirname "$0")/env.sh"
for arg in "$@"; do
  case "$arg" in
    -h|--help) awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"; exit 0 ;;
  esac
done
exec python -m formation_ctrl.recording.replay_node "$@"
