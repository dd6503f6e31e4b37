#!/usr/bin/env bash
# Reference simulation of a scenario (pure Python, no ROS):
#   scripts/reference.sh SCENARIO [--mode continuous|sampled] [--period-ms X] [--duration S] [--out DIR]
set -euo pipefail
source "$(dirname "$0")/env.sh"
exec python -m formation_ctrl.cli.reference_cli "$@"
