#!/usr/bin/env bash
# Starts the unicycle simulator node (/unicycle_sim) for a scenario.
# usage: scripts/sim.sh SCENARIO [--lockstep] [--param NAME:=VALUE]...
#   e.g. scripts/sim.sh paper_tracking_connected --lockstep --param real_time_factor:=1.0
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
source "$FORMATION_ROOT/scripts/_node_args.sh"
parse_node_args SCENARIO 1 "$@"
exec "$FORMATION_ROOT/install/unicycle_sim/lib/unicycle_sim/unicycle_sim" --ros-args \
  -p "scenario:=$scenario" -p "lockstep:=$lockstep" "${ros_params[@]}"
