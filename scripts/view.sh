#!/usr/bin/env bash
# Live view of a run in Foxglove: markers and a Foxglove WebSocket server on ws://127.0.0.1:8765
# (--help; README "Watching a run live"). --layout FILE writes the Foxglove layout instead.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
exec python -m formation_ctrl.cli.view_cli "$@"
