#!/usr/bin/env bash
# Starts the controller of one robot (/robot{ROBOT}/controller) for a scenario.
# usage: scripts/controller.sh SCENARIO ROBOT [--lockstep] [--param NAME:=VALUE]...
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
source "$FORMATION_ROOT/scripts/_node_args.sh"
parse_node_args 'SCENARIO ROBOT' 2 "$@"
robot=${positionals[1]}
if ! [[ $robot =~ ^[0-9]+$ ]]; then
  echo "controller.sh: ROBOT must be a robot id (1..n), got '$robot'" >&2
  exit 2
fi
exec "$FORMATION_ROOT/install/formation_ctrl/lib/formation_ctrl/controller" --ros-args \
  -r "__ns:=/robot$robot" -p "scenario:=$scenario" -p "robot_id:=$robot" \
  -p "lockstep:=$lockstep" -p use_sim_time:=true "${ros_params[@]}"
