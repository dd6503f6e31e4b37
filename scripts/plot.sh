#!/usr/bin/env bash
# Figures like the paper's (paths in the plane, tracking errors e^x and e^y per robot) plus
# coordination errors, V(t), v and omega, and a metrics report (metrics.json, metrics.md:
# times to 1 cm and 1 mm, final errors, peak |v| and |omega|, effect of each perturbation).
#
# usage: scripts/plot.sh RUN [--out DIR] [--scenario YAML] [--dpi N] [--no-figures]
#   RUN           a bag (directory or .mcap) or a reference-simulator run (.npz)
#   --out DIR     output directory (default: <bag>/plots, or <npz stem>-plots)
#   --scenario    scenario YAML (default: the one stored in the bag; for an .npz
#                 config/<scenario_name>.yaml)
# See docs/recording.md.
set -euo pipefail
source "$(dirname "$0")/env.sh"
for arg in "$@"; do
  case "$arg" in
    -h|--help) awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"; exit 0 ;;
  esac
done
exec python -m formation_ctrl.cli.plot_cli "$@"
