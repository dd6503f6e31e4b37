#!/usr/bin/env bash
# Makes the bag of a killed recorder open again (options: --help; docs/recording.md).
set -euo pipefail
source "$(dirname "$0")/env.sh"
exec python -m formation_ctrl.cli.bag_cli repair "$@"
