#!/usr/bin/env bash
# Reproduces Section IV of the paper: runs its four cases (config/paper_tracking_connected,
# paper_tracking_disconnected, paper_coordination_connected, paper_coordination_disconnected)
# on the distributed ROS 2 stack in lockstep (scripts/run.sh CONFIG --lockstep --bag DIR),
# writes the figures and metrics to docs/figures/<case>/ and docs/paper-results.md: each claim
# of Section IV with the measured numbers that support or contradict it, plus a cross-check
# against the reference simulator. Then, on the reference simulator: the printed IV-A centre vs
# the counter-clockwise one, the claims in continuous time, the coupling sweep (in
# docs/paper-results.md) and the clipped paper law vs the bounded law under robot limits (in
# docs/beyond-the-paper.md), with figures in docs/figures/.
#
# usage: scripts/reproduce_paper.sh [--reference] [--cases NAME...] [--duration S]
#                                   [--figures DIR] [--results FILE] [--beyond FILE]
#                                   [--work DIR] [--no-crosscheck] [--retries N]
#                                   [--from-bags DIR] [--extras-only | --no-extras]
#   --reference      use the reference simulator instead of the ROS stack (no ROS needed)
#   --cases NAME...  only these cases (tracking_connected, tracking_disconnected,
#                    coordination_connected, coordination_disconnected)
#   --duration S     shorten every run (the claims need the full length)
#   --work DIR       where the bags go (default: bags/reproduce-<timestamp>)
#   --no-crosscheck  do not run the reference simulator next to the ROS stack
#   --retries N      run a failed stack run again up to N times (default 1)
#   --from-bags DIR  no new runs: rebuild figures and report from DIR/<case> (earlier bags)
#   --extras-only    only the reference-only sections (the stack sections stay as they are)
#   --no-extras      skip the reference-only sections
set -euo pipefail
source "$(dirname "$0")/env.sh"
for arg in "$@"; do
  case "$arg" in
    -h|--help) awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"; exit 0 ;;
  esac
done
exec python -m formation_ctrl.analysis.report "$@"
