#!/usr/bin/env bash
# The main job: the paper's comparison, every registered observer with FTC (LO-FTC, EKF-FTC,
# MRAS-FTC), through the ROS 2 node graph.
#   scripts/compare_paper.sh [--scenario FILE] [--no-baselines] [--placement P] [--sequential]
#                            [--jobs N] [--foxglove [PORT]]
# Runs the scenario (default ros_ws/scenarios/paper.yaml) through one isolated graph per
# registered observer (imftc_observers.registry), N at a time (--jobs, default 2: each graph one
# component container by default, so one graph per core, the fastest arrangement measured,
# docs/performance.md; each of the N lanes has its own ROS domain and runs its graphs one after
# the other; --sequential = --jobs 1; --placement is passed to run_graph.sh), records the bags,
# adds FTC-off baselines from the monolithic simulator (bitwise the same computation as the
# graph: tests/graph), and writes the report into a new folder ros_ws/runs/<scenario>-<time>/.
# Installs everything on first use. --foxglove [PORT]: watch the graphs live in Foxglove, the
# i-th registered observer on PORT+i (default PORT 8765). Progress: one updating line per graph
# on a terminal (steps, steps/s, ETA), a line per graph and 10 % elsewhere.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
scenario="$ROOT/ros_ws/scenarios/paper.yaml"; baselines=1; placement=all; jobs=2; fox=
while [ $# -gt 0 ]; do
  case "$1" in
    --scenario) scenario=${2:-}; shift 2 ;;
    --no-baselines) baselines=0; shift ;;
    --placement) placement=${2:-}; shift 2 ;;
    --sequential) jobs=1; shift ;;
    --jobs) jobs=${2:-}; shift 2 ;;
    --foxglove) if [[ "${2:-}" =~ ^[0-9]+$ ]]; then fox=$2; shift 2; else fox=8765; shift; fi ;;
    *) echo "compare_paper: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
[[ "$jobs" =~ ^[1-9][0-9]*$ ]] || { echo "compare_paper: --jobs: expected a positive integer, got '$jobs'" >&2; exit 2; }
[ -f "$scenario" ] || { echo "compare_paper: scenario file not found: $scenario" >&2; exit 2; }
scenario=$(readlink -f "$scenario")
source "$ROOT/scripts/env.sh" || exit 1
source "$ROOT/scripts/lib.sh"
python - "$placement" <<'PY' || exit 2
import sys
from imftc_common import topology as T
try:
    T.placement(sys.argv[1])
except T.PlacementError as e:
    sys.exit(f'compare_paper: {e}')
PY
observers=($(python -m imftc_bringup.observer_arg --list)) || exit 1
n=${#observers[@]}
if [ -n "$fox" ]; then   # every port free before anything starts
  python - "$fox" "$n" <<'PY' || exit 2
import sys
from imftc_bringup.foxglove_bridge import BridgeConfigError, DEFAULT_HOST, check_port_free
port, n = int(sys.argv[1]), int(sys.argv[2])
try:
    for p in {port + i if port else 0 for i in range(n)}:
        check_port_free(DEFAULT_HOST, p)
except BridgeConfigError as e:
    sys.exit(f'compare_paper: --foxglove: {e}')
PY
fi
name=$(basename "$scenario" .yaml)
run="$ROOT/ros_ws/runs/$name-$(date +%Y%m%d-%H%M%S)"; mkdir -p "$run"
trap 'echo "compare_paper: interrupted, stopping" >&2; imftc_stop_all 6; exit 130' INT TERM
t0=$SECONDS
base=${ROS_DOMAIN_ID:-42}
lanes=$(( jobs < n ? jobs : n ))
label() { echo "$(echo "$1" | tr '[:lower:]' '[:upper:]')-FTC"; }
echo "compare_paper: $name through the node graph (placement $placement), ${observers[*]} with FTC, $lanes at a time (domains $((base + 1))-$((base + lanes))) -> $run" >&2
# lane j runs observers j, j+lanes, ... one after the other, in domain base+1+j; each graph's
# output goes to <observer>-ftc.out (what progress_watch follows)
watch=()
for ((j = 0; j < lanes; j++)); do
  mine=()
  for ((i = j; i < n; i += lanes)); do
    o=${observers[$i]}; port=""
    [ -z "$fox" ] || port=$(( fox > 0 ? fox + i : 0 ))
    mine+=("$o:$port")
    watch+=(--graph "$(label "$o")" LANE$j "$run/$o-ftc.out" "$run/$o-ftc.logs")
  done
  imftc_start "lane$j" "$run/lane$j.out" bash -c '
    dom=$1 script=$2 scn=$3 pl=$4 out=$5; shift 5
    for item in "$@"; do
      o=${item%%:*} port=${item#*:} live=""
      [ -z "$port" ] || live="--foxglove $port"
      env ROS_DOMAIN_ID=$dom bash "$script" --scenario "$scn" --placement "$pl" --observer "$o" \
        --out "$out/$o-ftc.mcap" $live > "$out/$o-ftc.out" 2>&1 ||
        { echo "$o-FTC: $(tail -n 1 "$out/$o-ftc.out")"; exit 1; }
    done' _ $((base + 1 + j)) "$ROOT/scripts/run_graph.sh" "$scenario" "$placement" "$run" "${mine[@]}"
  for k in "${!watch[@]}"; do [ "${watch[$k]}" = LANE$j ] && watch[$k]=${IMFTC_PIDS[$j]}; done
done
if [ -n "$fox" ] && [ "$fox" != 0 ]; then
  for i in "${!observers[@]}"; do echo "compare_paper: live view in Foxglove: $(label "${observers[$i]}") ws://127.0.0.1:$((fox + i))" >&2; done
fi
if [ $baselines = 1 ]; then   # FTC-off references, one after the other, beside the graphs
  imftc_start baselines "$run/baselines.out" bash -c '
    scn=$1 out=$2; shift 2
    for o in "$@"; do
      python -m imftc_bringup.sim --scenario "$scn" --observer "$o" --no-ftc --out "$out/$o-noftc.mcap" --quiet || exit 1
    done' _ "$scenario" "$run" "${observers[@]}"
fi
# progress of every graph until they end (returns at once if one fails)
python -m imftc_bringup.progress_watch --scenario "$scenario" "${watch[@]}"
while true; do
  running=0; failed=""
  for i in "${!IMFTC_PIDS[@]}"; do
    pid=${IMFTC_PIDS[$i]}
    [ "$pid" = 0 ] && continue          # finished and checked
    if kill -0 "$pid" 2>/dev/null; then running=$((running + 1)); continue; fi
    wait "$pid"; rc=$?
    [ $rc -eq 0 ] || failed="${IMFTC_NAMES[$i]} (exit $rc: $(tail -n 1 "$run/${IMFTC_NAMES[$i]}.out" 2>/dev/null || true))"
    IMFTC_PIDS[$i]=0
  done
  if [ -n "$failed" ]; then echo "compare_paper: $failed failed; see $run" >&2; imftc_stop_all 6; exit 1; fi
  [ $running -eq 0 ] && break
  sleep 0.2   # the FTC-off baselines, once the graphs are done
done
IMFTC_PIDS=()
bags=(); labels=()
for o in "${observers[@]}"; do bags+=("$run/$o-ftc.mcap"); labels+=("$(label "$o")"); done
if [ $baselines = 1 ]; then
  for o in "${observers[@]}"; do
    bags+=("$run/$o-noftc.mcap"); labels+=("$(echo "$o" | tr '[:lower:]' '[:upper:]') (FTC off, sim)")
  done
fi
"$ROOT/ros_ws/install/imftc_bringup/lib/imftc_bringup/report" "${bags[@]}" --labels "${labels[@]}" \
  --scenario "$scenario" --out "$run/report" || exit 1
echo "compare_paper: done in $((SECONDS - t0)) s; report: $run/report/report.md" >&2
echo "$run/report/report.md"
