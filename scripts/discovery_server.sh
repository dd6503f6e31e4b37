#!/usr/bin/env bash
# Runs a Fast DDS Discovery Server (server id 0) for nodes started with
# --discovery server[:PORT] (this host) or --discovery server:HOST:PORT (other hosts).
# usage: scripts/discovery_server.sh [--address ADDR] [--port PORT]
#   ADDR: the address it listens on (default 127.0.0.1; the host's address for other hosts)
#   PORT: UDP port (default 11811)
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
address=127.0.0.1
port=11811
while [[ $# -gt 0 ]]; do
  case "$1" in
    --address) address=${2:?--address needs a value}; shift 2 ;;
    --port) port=${2:?--port needs a value}; shift 2 ;;
    -h|--help) sed -n '2,6p' "$0"; exit 0 ;;
    *) echo "discovery_server.sh: unknown argument '$1' (try --help)" >&2; exit 2 ;;
  esac
done
# The server links the ROS wheels' libraries: the library path the venv's Python sets for itself.
LD_LIBRARY_PATH=$(python -c 'import os; print(os.environ.get("LD_LIBRARY_PATH", ""))')
export LD_LIBRARY_PATH
exec "$VIRTUAL_ENV/bin/fast-discovery-server" -i 0 -l "$address" -p "$port"
