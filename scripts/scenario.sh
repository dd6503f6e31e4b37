#!/usr/bin/env bash
# Scenario files: list robot ids, validate, or generate a scenario for N robots.
# usage: scripts/scenario.sh ids FILE | check FILE | generate N [options] -o FILE
#        (scripts/scenario.sh generate --help for the options)
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
exec python -m formation_ctrl.cli.scenario_cli "$@"
