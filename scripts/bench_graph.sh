#!/usr/bin/env bash
# Lockstep throughput of the real graph (recorder on) and of a null graph with the same topology,
# message types and hop count but trivial callbacks, for several placements, in ONE run.
#   scripts/bench_graph.sh [--scenario FILE] [--observer lo|ekf] [--repeat N]
#                          [--placements "all none GROUPS ..."]
# Prints per placement P: "graph[P]: BEST steps/s (median M of N)", "null graph[P]: ...",
# "ratio[P]: R" (best graph / best null), with steps/s from the plant's first to last step (no
# discovery and start-up). Runs are interleaved (placement x kind x repeat) so that a change in
# machine load falls on every variant alike.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
scenario="$ROOT/ros_ws/scenarios/smoke.yaml"; observer=ekf; repeat=3
placements="all none plant+fault_injector+ev+controller+observer_ekf+recorder,observer_lo"
while [ $# -gt 0 ]; do
  case "$1" in
    --scenario) scenario=$2; shift 2 ;;
    --observer) observer=$2; shift 2 ;;
    --repeat) repeat=$2; shift 2 ;;
    --placements) placements=$2; shift 2 ;;
    *) echo "bench_graph: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
source "$ROOT/scripts/env.sh" || exit 1
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
rate_of() { grep -ho '\[plant\]: run complete: .* steps/s' "$1".logs/*.log | grep -o '([0-9]*' | tr -d '(' | tail -1; }
: > "$tmp/rates"
for r in $(seq "$repeat"); do
  for p in $placements; do
    for kind in graph null; do
      extra=""; [ $kind = null ] && extra=--null
      bash "$ROOT/scripts/run_graph.sh" --scenario "$scenario" --observer "$observer" \
        --placement "$p" --out "$tmp/run.mcap" --quiet $extra \
        || { echo "bench_graph: $kind run with placement $p failed" >&2; exit 1; }
      echo "$p $kind $(rate_of "$tmp/run")" >> "$tmp/rates"
    done
  done
done
python3 - "$tmp/rates" $placements <<'PY'
import statistics, sys
rows = [ln.split() for ln in open(sys.argv[1])]
for p in sys.argv[2:]:
    best = {}
    for kind, label in (('graph', 'graph'), ('null', 'null graph')):
        v = [int(r[2]) for r in rows if r[0] == p and r[1] == kind]
        best[kind] = max(v)
        print(f'{label}[{p}]: {max(v)} steps/s (median {statistics.median(v):.0f} of {len(v)})')
    print(f"ratio[{p}]: {best['graph'] / best['null']:.2f}")
PY
