#!/usr/bin/env bash
# Paper-style figures, a metrics report and (--animation) a GIF/MP4 of bags or reference runs,
# one or many (--help; docs/recording.md).
set -euo pipefail
source "$(dirname "$0")/env.sh"
exec python -m formation_ctrl.cli.plot_cli "$@"
