# Sourced by every script (and by users: `source scripts/env.sh`): activates the venv and the
# workspace overlay, and sets safe ROS defaults unless the caller already set them.
#   ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST  keeps all DDS traffic on this machine
#   ROS_DOMAIN_ID=42                          choose your own per concurrently running stack
#   RMW_IMPLEMENTATION=rmw_fastrtps_cpp       the only RMW the PyPI wheels ship
#   FASTRTPS_DEFAULT_PROFILES_FILE=config/dds/fastdds.xml  Fast DDS defaults (a 100 ms
#                                             heartbeat: prompt repairs and acknowledgements)
# shellcheck shell=bash
FORMATION_ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
export FORMATION_ROOT
if [[ ! -x $FORMATION_ROOT/.venv/bin/python || ! -f $FORMATION_ROOT/install/local_setup.bash ]]; then
  echo "env.sh: the workspace is not set up: run $FORMATION_ROOT/scripts/setup.sh first" >&2
  return 1 2>/dev/null || exit 1
fi
# The ROS setup files are not written for `set -u`.
_formation_nounset=$([[ $- == *u* ]] && echo 1 || true)
set +u
# shellcheck disable=SC1091
source "$FORMATION_ROOT/.venv/bin/activate"
export AMENT_PREFIX_PATH=$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}
export CMAKE_PREFIX_PATH=$VIRTUAL_ENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}
# shellcheck disable=SC1091
source "$FORMATION_ROOT/install/local_setup.bash"
[[ -n $_formation_nounset ]] && set -u
unset _formation_nounset
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-42}
export RMW_IMPLEMENTATION=${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}
export FASTRTPS_DEFAULT_PROFILES_FILE=${FASTRTPS_DEFAULT_PROFILES_FILE:-$FORMATION_ROOT/config/dds/fastdds.xml}
export PYTHONUNBUFFERED=1
