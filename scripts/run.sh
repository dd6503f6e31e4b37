#!/usr/bin/env bash
# Runs a whole scenario as separate ROS 2 processes: the simulator, the virtual centre, one
# controller per robot and (by default) the recorder. Shows the simulator's progress, stops
# everything at the end or on Ctrl-C, leaves no process behind, and exits non-zero if any
# node died or the run failed.
#
# usage: scripts/run.sh [SCENARIO] [options]
#   SCENARIO            a YAML file, or a name under config/ (default: paper_tracking_connected)
#   --duration S        run length [s] (default: the scenario's)
#   --lockstep          deterministic lockstep sim time (default: real time)
#   --rate R            real-time factor: lockstep 0 = as fast as possible (default 0);
#                       real time: sim seconds per wall second (default 1)
#   --no-record         do not record
#   --bag DIR           record into DIR (default: bags/<scenario>-<YYYYmmdd-HHMMSS>)
#   --logs DIR          node logs go here (default: the bag directory, else a temporary one)
#   --v-max V --omega-max W   actuator limits for every controller [m/s, rad/s]
#   --link-delay K --link-loss P  inject a delay of K steps and a loss probability P on
#                       every neighbour link (deterministic; seed with --param)
#   --param NODE:NAME:=VALUE  extra ROS parameter for one node (sim, virtual_center,
#                       controller, recorder), repeatable
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
root=$FORMATION_ROOT
usage() { sed -n '2,22p' "$0" | sed 's/^# \{0,1\}//' >&2; }

scenario=paper_tracking_connected
duration=''
lockstep=false
rate=''
record=true
bag=''
logs=''
v_max=''
omega_max=''
link_delay=''
link_loss=''
declare -A extra=([sim]='' [virtual_center]='' [controller]='' [recorder]='')
positional=0
while (($#)); do
  case "$1" in
    --duration) duration=${2:?--duration needs seconds}; shift ;;
    --lockstep) lockstep=true ;;
    --rate) rate=${2:?--rate needs a factor}; shift ;;
    --no-record) record=false ;;
    --bag) bag=${2:?--bag needs a directory}; shift ;;
    --logs) logs=${2:?--logs needs a directory}; shift ;;
    --v-max) v_max=${2:?--v-max needs m/s}; shift ;;
    --omega-max) omega_max=${2:?--omega-max needs rad/s}; shift ;;
    --link-delay) link_delay=${2:?--link-delay needs steps}; shift ;;
    --link-loss) link_loss=${2:?--link-loss needs a probability}; shift ;;
    --param)
      spec=${2:?--param needs NODE:NAME:=VALUE}; node=${spec%%:*}
      [[ -v extra[$node] ]] || { echo "run.sh: --param: unknown node '$node'" >&2; exit 2; }
      extra[$node]+=" ${spec#*:}"; shift ;;
    -h|--help) usage; exit 0 ;;
    -*) echo "run.sh: unknown option '$1'" >&2; usage; exit 2 ;;
    *) ((positional++ == 0)) || { echo "run.sh: more than one scenario given" >&2; exit 2; }
       scenario=$1 ;;
  esac
  shift
done
number='^[0-9]+([.][0-9]+)?([eE][-+]?[0-9]+)?$'
for pair in "duration:$duration" "rate:$rate" "v-max:$v_max" "omega-max:$omega_max" \
    "link-loss:$link_loss" "link-delay:$link_delay"; do
  value=${pair#*:}
  if [[ -n $value && ! $value =~ $number ]]; then
    echo "run.sh: --${pair%%:*} must be a non-negative number, got '$value'" >&2
    exit 2
  fi
done
as_float() { [[ $1 == *[.eE]* ]] && echo "$1" || echo "$1.0"; }
[[ -z $duration ]] || duration=$(as_float "$duration")
[[ -z $rate ]] || rate=$(as_float "$rate")
[[ -z $v_max ]] || v_max=$(as_float "$v_max")
[[ -z $omega_max ]] || omega_max=$(as_float "$omega_max")
[[ -z $link_loss ]] || link_loss=$(as_float "$link_loss")
if [[ -n $link_delay && ! $link_delay =~ ^[0-9]+$ ]]; then
  echo "run.sh: --link-delay must be a whole number of steps, got '$link_delay'" >&2
  exit 2
fi
if [[ ! -f $scenario ]]; then
  for candidate in "$root/config/$scenario" "$root/config/$scenario.yaml"; do
    [[ -f $candidate ]] && { scenario=$candidate; break; }
  done
fi
[[ -f $scenario ]] || { echo "run.sh: scenario '$scenario' not found (nor under config/)" >&2; exit 2; }
scenario=$(cd "$(dirname "$scenario")" && pwd)/$(basename "$scenario")
name=$(basename "$scenario" .yaml)

# Validate the scenario once, here, with the error naming the key; also get the robot ids.
robots=$(python -m formation_ctrl.cli.scenario_cli ids "$scenario") || exit 2

if $record; then
  [[ -n $bag ]] || bag=$root/bags/$name-$(date +%Y%m%d-%H%M%S)
  [[ ! -e $bag ]] || { echo "run.sh: bag directory $bag already exists" >&2; exit 2; }
  mkdir -p "$(dirname "$bag")"
  bag=$(cd "$(dirname "$bag")" && pwd)/$(basename "$bag")
fi
if [[ -z $logs ]]; then
  logs=$(mktemp -d "${TMPDIR:-/tmp}/formation-run-$name-XXXXXX")
fi
mkdir -p "$logs"

mode_params=(-p "lockstep:=$lockstep")
sim_params=("${mode_params[@]}")
[[ -n $duration ]] && sim_params+=(-p "duration:=$duration")
if [[ -n $rate ]]; then
  sim_params+=(-p "real_time_factor:=$rate")
elif $lockstep; then
  sim_params+=(-p real_time_factor:=0.0)
fi
ctrl_params=("${mode_params[@]}")
[[ -n $v_max ]] && ctrl_params+=(-p "v_max:=$v_max")
[[ -n $omega_max ]] && ctrl_params+=(-p "omega_max:=$omega_max")
[[ -n $link_delay ]] && ctrl_params+=(-p "link_delay_steps:=$link_delay")
[[ -n $link_loss ]] && ctrl_params+=(-p "link_loss:=$link_loss")
wait_nodes='[/virtual_center'
for i in $robots; do wait_nodes+=",/robot$i/controller"; done
$record && wait_nodes+=',/recorder'
wait_nodes+=']'
to_params() { local out=() p; for p in $1; do out+=(-p "$p"); done; printf '%s\n' "${out[@]}"; }

declare -A pids=()
declare -A names=()
start() {  # start NAME LOGFILE COMMAND...
  local node=$1 log=$2
  shift 2
  "$@" > "$log" 2>&1 < /dev/null &
  pids[$node]=$!
  names[$!]=$node
}
stopping=false
cleanup() {
  stopping=true
  local pid
  for pid in "${pids[@]}"; do kill -INT "$pid" 2>/dev/null || true; done
  # Give each node 5 s to exit on SIGINT, then SIGKILL whatever is left.
  for pid in "${pids[@]}"; do timeout 5 tail --pid="$pid" -f /dev/null 2>/dev/null || true; done
  for pid in "${pids[@]}"; do kill -KILL "$pid" 2>/dev/null || true; done
  wait 2>/dev/null || true
}
interrupted() {
  echo 'run.sh: interrupted, stopping every node' >&2
  cleanup
  exit 130
}
trap interrupted INT TERM
trap cleanup EXIT

lib=$root/install
echo "run.sh: $name ($($lockstep && echo lockstep || echo real time)), robots: $robots; logs in $logs" >&2
if $record; then
  # shellcheck disable=SC2046
  start recorder "$logs/recorder.log" "$lib/formation_ctrl/lib/formation_ctrl/recorder" --ros-args \
    -p "scenario:=$scenario" -p "output:=$bag" -p use_sim_time:=true $(to_params "${extra[recorder]}")
fi
# shellcheck disable=SC2046
start virtual_center "$logs/virtual_center.log" "$lib/formation_ctrl/lib/formation_ctrl/virtual_center" \
  --ros-args -p "scenario:=$scenario" -p use_sim_time:=true $(to_params "${extra[virtual_center]}")
for i in $robots; do
  # shellcheck disable=SC2046
  start "controller$i" "$logs/controller$i.log" "$lib/formation_ctrl/lib/formation_ctrl/controller" \
    --ros-args -r "__ns:=/robot$i" -p "scenario:=$scenario" -p "robot_id:=$i" -p use_sim_time:=true \
    "${ctrl_params[@]}" $(to_params "${extra[controller]}")
done
# The simulator's log goes to the terminal too: it carries the progress lines.
# shellcheck disable=SC2046
"$lib/unicycle_sim/lib/unicycle_sim/unicycle_sim" --ros-args -p "scenario:=$scenario" \
  "${sim_params[@]}" -p "wait_for_nodes:=$wait_nodes" $(to_params "${extra[sim]}") \
  > >(tee "$logs/sim.log" >&2) 2>&1 < /dev/null &
pids[sim]=$!
names[$!]=sim

status=0
while true; do
  finished=''
  wait -n -p finished "${pids[@]}" && code=0 || code=$?
  node=${names[$finished]:-?}
  unset "pids[$node]"
  if [[ $node == sim ]]; then
    if ((code != 0)); then
      echo "run.sh: the simulator failed (exit $code); see $logs/sim.log" >&2
      status=1
    fi
    break
  fi
  echo "run.sh: node $node died (exit $code) before the run ended; last lines of its log:" >&2
  tail -n 15 "$logs/$node.log" >&2 || true
  status=1
  break
done
# Stop the rest; the recorder last, so it sees every message of the run.
recorder_pid=${pids[recorder]:-}
unset 'pids[recorder]'
for pid in "${pids[@]}"; do kill -INT "$pid" 2>/dev/null || true; done
for node in "${!pids[@]}"; do
  # A node gets 10 s to exit on SIGINT; one that hangs is killed and reported (not a failure
  # of the run, whose data is complete).
  if ! timeout 10 tail --pid="${pids[$node]}" -f /dev/null 2>/dev/null; then
    echo "run.sh: node $node did not exit within 10 s of SIGINT; killing it" >&2
    kill -KILL "${pids[$node]}" 2>/dev/null || true
  fi
  if ! wait "${pids[$node]}" 2>/dev/null; then
    code=$?
    # 130 = stopped by our SIGINT while shutting down (normal), 137 = killed above.
    if ((code != 0 && code != 130 && code != 137)); then
      echo "run.sh: node $node exited with $code while stopping; see $logs/$node.log" >&2
      status=1
    fi
  fi
  unset "pids[$node]"
done
if [[ -n $recorder_pid ]]; then
  pids[recorder]=$recorder_pid
  kill -INT "$recorder_pid" 2>/dev/null || true
  if ! wait "$recorder_pid"; then
    echo "run.sh: the recorder failed; see $logs/recorder.log" >&2
    status=1
  fi
  unset 'pids[recorder]'
  grep -h 'messages' "$logs/recorder.log" | tail -n 20 >&2 || true
  echo "run.sh: recorded to $bag" >&2
fi
trap - EXIT
cleanup
exit $status
