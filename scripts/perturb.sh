#!/usr/bin/env bash
# Displaces a robot of a running simulation through the /perturb service and prints the reply.
# usage: scripts/perturb.sh ROBOT DX DY [DTHETA]     (metres, metres, radians; world frame)
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
exec "$FORMATION_ROOT/install/formation_ctrl/lib/formation_ctrl/perturb" "$@"
