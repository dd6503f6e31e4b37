#!/usr/bin/env bash
# Changes the formation of a running stack through the change_formation service of the virtual
# centre and prints the reply (exit 0 accepted, 1 refused, 2 bad input, 3 no answer).
# usage: scripts/change_formation.sh CHANGE [--timeout S]
#   CHANGE: a YAML file, '-' (stdin) or inline YAML/JSON, e.g. '{edges: {cut: [[1, 2]]}}'
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
exec python -m formation_ctrl.ros.change_client "$@"
