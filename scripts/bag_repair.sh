#!/usr/bin/env bash
# Makes a bag whose recorder was killed (SIGKILL, power loss) open again: copies every complete
# MCAP chunk into a new, indexed MCAP file (the old file is kept as <file>.truncated) and
# rewrites metadata.yaml and counts.json. A complete bag is left alone.
#
# usage: scripts/bag_repair.sh BAG [--no-backup] [--force]
#   --no-backup   do not keep the original file
#   --force       rewrite the MCAP file even if the bag is complete
# Exit status 0 when the bag opens afterwards, 1 if nothing could be recovered.
set -euo pipefail
source "$(dirname "$0")/env.sh"
for arg in "$@"; do
  case "$arg" in
    -h|--help) awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"; exit 0 ;;
  esac
done
exec python -m formation_ctrl.cli.bag_cli repair "$@"
