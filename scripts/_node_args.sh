# Shared argument handling of the per-node scripts (sourced, not run).
# Sets: scenario (absolute path), lockstep (true|false), ros_params (array of -p NAME:=VALUE).
# shellcheck shell=bash
node_usage() {
  cat >&2 <<USAGE
usage: $(basename "$0") $1 [--lockstep] [--param NAME:=VALUE]...
  --lockstep          deterministic lockstep mode (every node of a run must agree)
  --param NAME:=VALUE  extra ROS parameter for the node (repeatable)
USAGE
}

parse_node_args() {
  # $1: usage text for positionals; $2: number of positionals; rest: the arguments.
  local usage=$1 count=$2
  shift 2
  positionals=()
  lockstep=false
  ros_params=()
  while (($#)); do
    case "$1" in
      --lockstep) lockstep=true ;;
      --param) [[ $# -ge 2 ]] || { node_usage "$usage"; exit 2; }; ros_params+=(-p "$2"); shift ;;
      -h|--help) node_usage "$usage"; exit 0 ;;
      -*) echo "$(basename "$0"): unknown option '$1'" >&2; node_usage "$usage"; exit 2 ;;
      *) positionals+=("$1") ;;
    esac
    shift
  done
  if [[ ${#positionals[@]} -ne $count ]]; then
    node_usage "$usage"
    exit 2
  fi
  scenario=${positionals[0]}
  if [[ ! -f $scenario ]]; then
    if [[ -f $FORMATION_ROOT/config/$scenario ]]; then
      scenario=$FORMATION_ROOT/config/$scenario
    elif [[ -f $FORMATION_ROOT/config/$scenario.yaml ]]; then
      scenario=$FORMATION_ROOT/config/$scenario.yaml
    else
      echo "$(basename "$0"): scenario file '$scenario' not found (nor under config/)" >&2
      exit 2
    fi
  fi
  scenario=$(cd "$(dirname "$scenario")" && pwd)/$(basename "$scenario")
}
