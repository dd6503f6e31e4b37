#!/usr/bin/env bash
# Benchmarks: lockstep speed of the real stack beside the transport floor (a bare rclpy chain
# of the same hops, measured in the same run), for the paper's IV-A case (3 robots, 200 Hz)
# and a 10-robot ring; then the recorder's zero-loss throughput when its benchmark exists.
# Prints the machine's details and a markdown table; raw JSON lines go to benchmarks/results/.
# usage: scripts/bench.sh [--repeat N] [--duration S]     (defaults: 3 rounds, 10 s of sim time)
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
root=$FORMATION_ROOT
repeat=3
duration=10
while (($#)); do
  case "$1" in
    --repeat) repeat=${2:?}; shift ;;
    --duration) duration=${2:?}; shift ;;
    -h|--help) sed -n '2,6p' "$0" | sed 's/^# //'; exit 0 ;;
    *) echo "bench.sh: unknown argument '$1'" >&2; exit 2 ;;
  esac
  shift
done
export ROS_DOMAIN_ID=${BENCH_DOMAIN_ID:-$((200 + $$ % 30))}
mkdir -p "$root/benchmarks/results"
out=$root/benchmarks/results/bench-$(date +%Y%m%d-%H%M%S).jsonl
: > "$out"

echo "## Machine"
echo "- CPU: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), $(nproc) cores"
echo "- memory: $(free -g | awk '/Mem:/ {print $2}') GiB; kernel $(uname -r)"
echo "- Python $(python -c 'import sys; print(sys.version.split()[0])'), rclpy $(pip show ros-jazzy-rclpy 2>/dev/null | awk '/^Version/ {print $2}'), RMW ${RMW_IMPLEMENTATION}"
echo "- load average before: $(cut -d' ' -f1-3 /proc/loadavg)"
echo

ten=$root/config/ten_robots_ring.yaml
iva=$root/config/paper_tracking_connected.yaml
half=$(python -c "print($duration / 2)")
# The bare chain runs as many steps as the stack does in S seconds at the scenario's rate.
steps_in() {
  python -c 'import sys; from formation_ctrl.core.scenario import load_scenario
print(round(float(sys.argv[2]) * load_scenario(sys.argv[1]).control_rate))' "$1" "$2"
}
steps3=$(steps_in "$iva" "$duration")
steps10=$(steps_in "$ten" "$half")
for round in $(seq "$repeat"); do
  echo "round $round of $repeat ..." >&2
  python "$root/benchmarks/bare_chain.py" --scenario "$iva" --steps "$steps3" >> "$out"
  python "$root/benchmarks/stack_bench.py" "$iva" --duration "$duration" >> "$out"
  python "$root/benchmarks/bare_chain.py" --scenario "$ten" --steps "$steps10" >> "$out"
  python "$root/benchmarks/stack_bench.py" "$ten" --duration "$half" >> "$out"
done
python - "$out" <<'PY'
import json, statistics, sys
rows = [json.loads(line) for line in open(sys.argv[1])]
print('## Lockstep speed (median of rounds)')
print()
print('| case | robots | bare chain steps/s | stack steps/s | stack / bare | real-time factor '
      '| CPU ms/step bare | CPU ms/step stack |')
print('|---|---|---|---|---|---|---|---|')
for robots in sorted({r['robots'] for r in rows}):
    bare = [r for r in rows if r['benchmark'] == 'bare_chain' and r['robots'] == robots]
    stack = [r for r in rows if r['benchmark'] == 'stack_lockstep' and r['robots'] == robots]
    med = lambda xs, k: statistics.median(x[k] for x in xs)
    b, s = med(bare, 'steps_per_s'), med(stack, 'steps_per_s')
    print(f"| {stack[0]['scenario']} | {robots} | {b:.0f} | {s:.0f} | {100 * s / b:.0f} % "
          f"| {med(stack, 'real_time_factor'):.2f} | {med(bare, 'cpu_ms_per_step'):.2f} "
          f"| {med(stack, 'cpu_ms_per_step'):.2f} |")
print()
for r in rows:
    if r['benchmark'] == 'stack_lockstep':
        print(f"- {r['scenario']}: CPU ms per step by node {r['cpu_ms_per_step_by_node']}")
PY
if [[ -f $root/benchmarks/recorder_throughput.py ]]; then
  echo
  echo '## Recorder throughput'
  python "$root/benchmarks/recorder_throughput.py" --markdown
fi
echo
echo "raw results: $out"
