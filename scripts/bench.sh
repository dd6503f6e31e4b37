#!/usr/bin/env bash
# Benchmarks of the step path (docs/benchmarks.md), unattended, round-interleaved:
#   1. lockstep speed of the paper's IV-A case (3 robots, 200 Hz) and the 10-robot ring: per
#      round the transport floor (benchmarks/bare_chain.py) on the lean loop and on rclpy's
#      SingleThreadedExecutor, then the stack (benchmarks/stack_bench.py), then the baseline
#      tree's stack if --baseline is given;
#   2. real time: the full paper run (60 s) and the ring (40 s), each alone and beside a
#      one-core CPU hog, for this tree and the baseline; the paper run also with the nodes on
#      SCHED_FIFO (FORMATION_RT_PRIORITY, formation_ctrl.ros.scheduling; needs root or
#      CAP_SYS_NICE, else those rows show normal scheduling's figures);
#   3. the cost of one message of each type (benchmarks/message_costs.py).
# Prints markdown (machine, date, tables, the issue's targets) to paste into docs/benchmarks.md;
# the raw JSON lines go to benchmarks/results/bench-<date>.jsonl.
# usage: scripts/bench.sh [--quick] [--rounds N] [--rt-rounds N] [--rt-priority P]
#                         [--baseline REF] [--no-messages]
#   --quick         one round, lockstep 5 s (ring 2.5 s), real time 20 s (ring 15 s): minutes
#   --rounds N      lockstep rounds (default 3); --rt-rounds N real-time rounds (default 2)
#   --rt-priority P the SCHED_FIFO priority of those rows (default 10; 0: no such rows)
#   --baseline REF  also measure the stack of another version: a built checkout (a directory
#                   with install/ and .venv), or a commit (e.g. 682d572, the step path before
#                   issue 10), which is exported and built once into /tmp/formation-baseline-SHA
#                   with this tree's .venv (about two minutes)
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
root=$FORMATION_ROOT
rounds=3
rt_rounds=2
lockstep_s=10
rt3_s=60
rt10_s=40
baseline=''
messages=1
priority=10
while (($#)); do
  case "$1" in
    --quick) rounds=1; rt_rounds=1; lockstep_s=5; rt3_s=20; rt10_s=15 ;;
    --rt-priority) priority=${2:?}; shift ;;
    --rounds) rounds=${2:?}; shift ;;
    --rt-rounds) rt_rounds=${2:?}; shift ;;
    --baseline) baseline=${2:?}; shift ;;
    --no-messages) messages=0 ;;
    -h|--help) sed -n '2,22p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "bench.sh: unknown argument '$1' (try --help)" >&2; exit 2 ;;
  esac
  shift
done
# build_baseline COMMIT: the directory of that commit's tree, exported and built once.
build_baseline() {
  local sha dir
  sha=$(git -C "$root" rev-parse --short "$1^{commit}") || return 1
  dir=${TMPDIR:-/tmp}/formation-baseline-$sha
  if [[ ! -f $dir/install/local_setup.bash ]]; then
    echo "building the baseline $sha in $dir ..." >&2
    rm -rf "$dir" && mkdir -p "$dir"
    git -C "$root" archive "$sha" | tar -x -C "$dir"
    ln -s "$root/.venv" "$dir/.venv"
    (
      cd "$dir" && source .venv/bin/activate
      export AMENT_PREFIX_PATH=$VIRTUAL_ENV CMAKE_PREFIX_PATH=$VIRTUAL_ENV
      mkdir -p log
      colcon --log-base log build --symlink-install --base-paths src --build-base build \
        --install-base install --event-handlers console_cohesion- summary- \
        --cmake-args -DPython3_EXECUTABLE="$VIRTUAL_ENV/bin/python" -DBUILD_TESTING=OFF \
        > log/colcon-build.txt 2>&1 < /dev/null
    ) || { echo "bench.sh: building $sha failed ($dir/log/colcon-build.txt)" >&2; return 1; }
  fi
  echo "$dir"
}
if [[ -n $baseline && ! -d $baseline ]]; then
  baseline=$(build_baseline "$baseline") || exit 2
fi
if [[ -n $baseline ]]; then
  baseline=$(cd "$baseline" && pwd)
  if [[ ! -f $baseline/scripts/env.sh || ! -f $baseline/install/local_setup.bash ]]; then
    echo "bench.sh: --baseline $baseline is not a built checkout of this project" >&2
    exit 2
  fi
fi
export ROS_DOMAIN_ID=${BENCH_DOMAIN_ID:-$((200 + $$ % 30))}
mkdir -p "$root/benchmarks/results"
out=$root/benchmarks/results/bench-$(date +%Y%m%d-%H%M%S).jsonl
: > "$out"
load_before=$(cut -d' ' -f1-3 /proc/loadavg)

# record ROUND COMMAND...: run one benchmark, append its JSON lines tagged with the round.
record() {
  local round=$1
  shift
  if ! "$@" | python -c '
import json, os, sys
for line in sys.stdin:
    if line.startswith("{"):
        print(json.dumps({**json.loads(line), "round": int(sys.argv[1]),
                          "load_after": os.getloadavg()[0]}))
' "$round" >> "$out"; then
    echo "bench.sh: failed (left out): $*" >&2
  fi
}

iva=$root/config/paper_tracking_connected.yaml
ring=$root/config/ten_robots_ring.yaml
ring_s=$(python -c "print($lockstep_s / 2)")
steps3=$((lockstep_s * 200))
steps10=$(python -c "print(round($ring_s * 200))")
for round in $(seq "$rounds"); do
  echo "lockstep round $round of $rounds ..." >&2
  for case in 3 10; do
    if [[ $case == 3 ]]; then scenario=$iva; steps=$steps3; seconds=$lockstep_s
    else scenario=$ring; steps=$steps10; seconds=$ring_s; fi
    for executor in lean single; do
      record "$round" python "$root/benchmarks/bare_chain.py" --scenario "$scenario" \
        --steps "$steps" --executor "$executor"
    done
    record "$round" python "$root/benchmarks/stack_bench.py" "$scenario" --duration "$seconds"
    if [[ -n $baseline ]]; then
      record "$round" python "$root/benchmarks/stack_bench.py" "$scenario" --duration "$seconds" \
        --tree "$baseline" --label baseline
    fi
  done
done
for round in $(seq "$rt_rounds"); do
  echo "real-time round $round of $rt_rounds ..." >&2
  for case in 3 10; do
    if [[ $case == 3 ]]; then scenario=$iva; seconds=$rt3_s; else scenario=$ring; seconds=$rt10_s; fi
    for hog in '' --hog; do
      record "$round" python "$root/benchmarks/stack_bench.py" "$scenario" --real-time \
        --duration "$seconds" $hog
      if [[ $case == 3 && $priority != 0 ]]; then
        record "$round" python "$root/benchmarks/stack_bench.py" "$scenario" --real-time \
          --duration "$seconds" $hog --rt-priority "$priority"
      fi
      if [[ -n $baseline ]]; then
        record "$round" python "$root/benchmarks/stack_bench.py" "$scenario" --real-time \
          --duration "$seconds" $hog --tree "$baseline" --label baseline
      fi
    done
  done
done
if ((messages)); then
  echo "message costs ..." >&2
  record 1 python "$root/benchmarks/message_costs.py" --count 1000
fi
python "$root/benchmarks/bench_report.py" "$out" --load-before "$load_before" \
  --load-after "$(cut -d' ' -f1-3 /proc/loadavg)"
echo
echo "raw results: $out"
