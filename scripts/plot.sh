#!/usr/bin/env bash
# Paper-style figures and a metrics report of a bag or a reference run (--help; docs/recording.md).
set -euo pipefail
source "$(dirname "$0")/env.sh"
exec python -m formation_ctrl.cli.plot_cli "$@"
