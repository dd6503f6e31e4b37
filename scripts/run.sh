#!/usr/bin/env bash
# Runs a whole scenario as separate ROS 2 processes (recorder, virtual centre, controllers,
# simulator) and supervises them: formation_ctrl.launch. Options: scripts/run.sh --help.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
exec python -m formation_ctrl.launch run "$@"
