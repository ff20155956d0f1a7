#!/usr/bin/env bash
# Lockstep throughput of the real graph (recorder on) and of a null graph with the same topology,
# message types and hop count but trivial callbacks, measured in the same run.
#   scripts/bench_graph.sh [--scenario FILE] [--observer lo|ekf]
# Prints: "graph: N steps/s", "null graph: N steps/s", "ratio: R" (steps/s from the plant's
# first to last step, i.e. without discovery and start-up).
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
scenario="$ROOT/ros_ws/scenarios/smoke.yaml"; observer=ekf
while [ $# -gt 0 ]; do
  case "$1" in
    --scenario) scenario=$2; shift 2 ;;
    --observer) observer=$2; shift 2 ;;
    *) echo "bench_graph: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
source "$ROOT/scripts/env.sh" || exit 1
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
rate_of() { grep -o 'run complete: .* steps/s' "$1" | grep -o '([0-9]*' | tr -d '(' | tail -1; }
for kind in graph null; do
  extra=""; [ $kind = null ] && extra=--null
  bash "$ROOT/scripts/run_graph.sh" --scenario "$scenario" --observer "$observer" \
    --out "$tmp/$kind.mcap" --quiet $extra || { echo "bench_graph: $kind run failed" >&2; exit 1; }
done
g=$(rate_of "$tmp/graph.logs/plant.log"); n=$(rate_of "$tmp/null.logs/plant.log")
echo "graph: $g steps/s"
echo "null graph: $n steps/s"
python3 -c "print(f'ratio: {$g / $n:.2f}')"
