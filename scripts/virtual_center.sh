#!/usr/bin/env bash
# Starts the virtual-centre node (/virtual_center) with the arguments run.sh would give it.
# It has no mode (the same in real time and lockstep), so it takes no --lockstep.
# usage: scripts/virtual_center.sh SCENARIO [--param NAME:=VALUE]...
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
exec python -m formation_ctrl.launch node virtual_center "$@"
