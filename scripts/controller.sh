#!/usr/bin/env bash
# Starts the controller of one robot (/robot{ROBOT}/controller) with the arguments run.sh would
# give it.
# usage: scripts/controller.sh SCENARIO ROBOT [--lockstep] [--v-max V] [--omega-max W]
#                              [--link-delay K] [--link-loss P] [--param NAME:=VALUE]...
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
exec python -m formation_ctrl.launch node controller "$@"
