#!/usr/bin/env bash
# Lockstep throughput of the real graph (recorder on) and of a null graph with the same topology,
# message types and hop count but trivial callbacks, for several placements, in ONE run.
#   scripts/bench_graph.sh [--scenario FILE] [--observer NAME] [--repeat N]
#                          [--placements "all none GROUPS ..."]
# Prints per placement P: "graph[P]: BEST steps/s (median M of N)", "null graph[P]: ...",
# "ratio[P]: R" (best graph / best null), with steps/s from the plant's first to last step (no
# discovery and start-up). Runs are interleaved (placement x kind x repeat) so that a change in
# machine load falls on every variant alike.
# With a Foxglove client connected (first placement only; --no-foxglove skips these runs):
# "foxglove[P]" = run_graph --foxglove (the recorder serves) with a client subscribed to every
# channel, "foxglove bridge[P]" = the same client on a separate foxglove_bridge process; each
# with "slowdown: S %" of its median against the graph's median.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
scenario="$ROOT/ros_ws/scenarios/smoke.yaml"; observer=ekf; repeat=3; fox=1
placements="all none plant+fault_injector+ev+controller+observer_ekf+recorder,observer_lo"
while [ $# -gt 0 ]; do
  case "$1" in
    --scenario) scenario=$2; shift 2 ;;
    --observer) observer=$2; shift 2 ;;
    --repeat) repeat=$2; shift 2 ;;
    --placements) placements=$2; shift 2 ;;
    --no-foxglove) fox=0; shift ;;
    *) echo "bench_graph: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
source "$ROOT/scripts/env.sh" || exit 1
source "$ROOT/scripts/lib.sh"
tmp=$(mktemp -d); trap 'imftc_stop_all 5; rm -rf "$tmp"' EXIT
scenario=$(readlink -f "$scenario")
free_port() { python -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
client() {  # a Foxglove client on port $1, subscribed to every channel, reading until idle
  imftc_start client "$tmp/client.log" python -m imftc_bringup.foxglove_client "$1" --wait 60 --idle 5
}
fox_run() {  # kind placement: one graph run with a Foxglove client connected
  local kind=$1 p=$2 port
  IMFTC_PIDS=(); IMFTC_NAMES=()
  if [ "$kind" = foxglove ]; then
    port=$(free_port); client "$port"
    bash "$ROOT/scripts/run_graph.sh" --scenario "$scenario" --observer "$observer" \
      --placement "$p" --out "$tmp/run.mcap" --quiet --foxglove "$port" >/dev/null || return 1
  else
    imftc_start bridge "$tmp/bridge.log" "$ROOT/ros_ws/install/imftc_bringup/lib/imftc_bringup/foxglove_bridge" \
      --ros-args -p "scenario:=$scenario" -p port:=0
    for _ in $(seq 300); do grep -q 'serving ws://' "$tmp/bridge.log" && break; sleep 0.1; done
    port=$(grep -o 'serving ws://[0-9.]*:[0-9]*' "$tmp/bridge.log" | cut -d: -f3)
    [ -n "$port" ] || { echo "bench_graph: the bridge did not start: $(tail -n 1 "$tmp/bridge.log")" >&2; return 1; }
    client "$port"
    bash "$ROOT/scripts/run_graph.sh" --scenario "$scenario" --observer "$observer" \
      --placement "$p" --out "$tmp/run.mcap" --quiet || return 1
  fi
  wait "${IMFTC_PIDS[-1]}" 2>/dev/null   # the client ends when the server closes or is idle
  imftc_stop_all 5
  grep -h 'foxglove_client: ' "$tmp/client.log" | tail -n 1 >&2
}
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
    if [ $fox = 1 ] && [ "$p" = "${placements%% *}" ]; then
      for kind in foxglove bridge; do
        fox_run $kind "$p" || { echo "bench_graph: $kind run with placement $p failed" >&2; exit 1; }
        echo "$p $kind $(rate_of "$tmp/run")" >> "$tmp/rates"
      done
    fi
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
    g = statistics.median(int(r[2]) for r in rows if r[0] == p and r[1] == 'graph')
    for kind, label in (('foxglove', 'foxglove'), ('bridge', 'foxglove bridge')):
        v = [int(r[2]) for r in rows if r[0] == p and r[1] == kind]
        if v:
            m = statistics.median(v)
            print(f'{label}[{p}]: {max(v)} steps/s (median {m:.0f} of {len(v)}), '
                  f'slowdown with a client: {100 * (1 - m / g):.1f} %')
    for kind in ('graph', 'null', 'foxglove', 'bridge'):   # the raw runs, in run order
        v = [r[2] for r in rows if r[0] == p and r[1] == kind]
        if v:
            print(f'  runs {kind}[{p}]: {" ".join(v)}')
PY
