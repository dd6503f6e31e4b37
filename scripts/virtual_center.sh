#!/usr/bin/env bash
# Starts the virtual-centre node (/virtual_center) for a scenario.
# usage: scripts/virtual_center.sh SCENARIO [--lockstep] [--param NAME:=VALUE]...
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
source "$FORMATION_ROOT/scripts/_node_args.sh"
parse_node_args SCENARIO 1 "$@"
exec "$FORMATION_ROOT/install/formation_ctrl/lib/formation_ctrl/virtual_center" --ros-args \
  -p "scenario:=$scenario" -p use_sim_time:=true "${ros_params[@]}"
