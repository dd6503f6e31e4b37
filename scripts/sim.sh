#!/usr/bin/env bash
# Starts the unicycle simulator node (/unicycle_sim) with the arguments run.sh would give it.
# usage: scripts/sim.sh SCENARIO [--lockstep] [--duration S] [--rate R] [--param NAME:=VALUE]...
#   e.g. scripts/sim.sh paper_tracking_connected --lockstep --rate 1      (--help: all options)
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
exec python -m formation_ctrl.launch node sim "$@"
