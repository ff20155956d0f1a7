#!/usr/bin/env bash
# The main job: the paper's comparison, LO-FTC vs EKF-FTC, through the ROS 2 node graph.
#   scripts/compare_paper.sh [--scenario FILE] [--no-baselines] [--placement P] [--sequential]
#                            [--foxglove [PORT]]
# Runs the scenario (default ros_ws/scenarios/paper.yaml) through two isolated graphs in
# parallel (two ROS domains; each graph one component container by default, so one graph per
# core: the fastest arrangement measured, docs/performance.md; --sequential runs them one after
# the other, --placement is passed to run_graph.sh), records both bags, adds FTC-off baselines from the monolithic
# simulator (bitwise the same computation as the graph: tests/graph), and writes the report
# into a new folder ros_ws/runs/<scenario>-<time>/. Installs everything on first use.
# --foxglove [PORT]: watch both graphs live in Foxglove, LO-FTC on PORT (default 8765) and
# EKF-FTC on PORT+1. Progress: one updating line per graph on a terminal (steps, steps/s, ETA),
# a line per graph and 10 % elsewhere.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
scenario="$ROOT/ros_ws/scenarios/paper.yaml"; baselines=1; placement=all; sequential=0; fox=
while [ $# -gt 0 ]; do
  case "$1" in
    --scenario) scenario=${2:-}; shift 2 ;;
    --no-baselines) baselines=0; shift ;;
    --placement) placement=${2:-}; shift 2 ;;
    --sequential) sequential=1; shift ;;
    --foxglove) if [[ "${2:-}" =~ ^[0-9]+$ ]]; then fox=$2; shift 2; else fox=8765; shift; fi ;;
    *) echo "compare_paper: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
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
lo_live=(); ekf_live=()
if [ -n "$fox" ]; then   # both ports free before anything starts
  python - "$fox" <<'PY' || exit 2
import sys
from imftc_bringup.foxglove_bridge import BridgeConfigError, DEFAULT_HOST, check_port_free
port = int(sys.argv[1])
try:
    for p in {port, port + 1 if port else 0}:
        check_port_free(DEFAULT_HOST, p)
except BridgeConfigError as e:
    sys.exit(f'compare_paper: --foxglove: {e}')
PY
  lo_live=(--foxglove "$fox"); ekf_live=(--foxglove $(( fox > 0 ? fox + 1 : 0 )))
fi
name=$(basename "$scenario" .yaml)
run="$ROOT/ros_ws/runs/$name-$(date +%Y%m%d-%H%M%S)"; mkdir -p "$run"
trap 'echo "compare_paper: interrupted, stopping" >&2; imftc_stop_all 6; exit 130' INT TERM
t0=$SECONDS
base=${ROS_DOMAIN_ID:-42}
how=$([ $sequential = 1 ] && echo "one after the other" || echo "in parallel")
echo "compare_paper: $name through the node graph (placement $placement), LO-FTC (domain $((base + 1))) and EKF-FTC (domain $((base + 2))) $how -> $run" >&2
if [ $sequential = 1 ]; then   # one process group running both graphs in turn
  imftc_start graph_lo "$run/lo-ftc.out" bash -c '
    env ROS_DOMAIN_ID=$1 bash "$2" --scenario "$3" --placement "$4" --observer lo --out "$5/lo-ftc.mcap" $7 &&
    env ROS_DOMAIN_ID=$6 bash "$2" --scenario "$3" --placement "$4" --observer ekf --out "$5/ekf-ftc.mcap" $8 > "$5/ekf-ftc.out" 2>&1' \
    _ $((base + 1)) "$ROOT/scripts/run_graph.sh" "$scenario" "$placement" "$run" $((base + 2)) "${lo_live[*]}" "${ekf_live[*]}"
else
  imftc_start graph_lo "$run/lo-ftc.out" env ROS_DOMAIN_ID=$((base + 1)) \
    bash "$ROOT/scripts/run_graph.sh" --scenario "$scenario" --observer lo \
    --placement "$placement" --out "$run/lo-ftc.mcap" "${lo_live[@]}"
  imftc_start graph_ekf "$run/ekf-ftc.out" env ROS_DOMAIN_ID=$((base + 2)) \
    bash "$ROOT/scripts/run_graph.sh" --scenario "$scenario" --observer ekf \
    --placement "$placement" --out "$run/ekf-ftc.mcap" "${ekf_live[@]}"
fi
[ -z "$fox" ] || [ "$fox" = 0 ] || echo "compare_paper: live view in Foxglove: LO-FTC ws://127.0.0.1:$fox, EKF-FTC ws://127.0.0.1:$((fox + 1)) (layout: ros_ws/foxglove/imftc_layout.json)" >&2
gpid=${IMFTC_PIDS[0]}; epid=${IMFTC_PIDS[$([ $sequential = 1 ] && echo 0 || echo 1)]}
if [ $baselines = 1 ]; then   # FTC-off references, one after the other, beside the graphs
  imftc_start baselines "$run/baselines.out" bash -c "
    python -m imftc_bringup.sim --scenario '$scenario' --observer lo --no-ftc --out '$run/lo-noftc.mcap' --quiet &&
    python -m imftc_bringup.sim --scenario '$scenario' --observer ekf --no-ftc --out '$run/ekf-noftc.mcap' --quiet"
fi
# progress of both graphs until they end (returns at once if one fails)
python -m imftc_bringup.progress_watch --scenario "$scenario" \
  --graph LO-FTC "$gpid" "$run/lo-ftc.out" "$run/lo-ftc.logs" \
  --graph EKF-FTC "$epid" "$run/ekf-ftc.out" "$run/ekf-ftc.logs"
while true; do
  running=0; failed=""
  for i in "${!IMFTC_PIDS[@]}"; do
    pid=${IMFTC_PIDS[$i]}
    [ "$pid" = 0 ] && continue          # finished and checked
    if kill -0 "$pid" 2>/dev/null; then running=$((running + 1)); continue; fi
    wait "$pid"; rc=$?
    [ $rc -eq 0 ] || failed="${IMFTC_NAMES[$i]} (exit $rc: $(tail -n 1 "$run/${IMFTC_NAMES[$i]#graph_}-ftc.out" 2>/dev/null || true))"
    IMFTC_PIDS[$i]=0
  done
  if [ -n "$failed" ]; then echo "compare_paper: $failed failed; see $run" >&2; imftc_stop_all 6; exit 1; fi
  [ $running -eq 0 ] && break
  sleep 0.2   # the FTC-off baselines, once the graphs are done
done
IMFTC_PIDS=()
bags=("$run/lo-ftc.mcap" "$run/ekf-ftc.mcap"); labels=(LO-FTC EKF-FTC)
if [ $baselines = 1 ]; then bags+=("$run/lo-noftc.mcap" "$run/ekf-noftc.mcap"); labels+=("LO (FTC off, sim)" "EKF (FTC off, sim)"); fi
"$ROOT/ros_ws/install/imftc_bringup/lib/imftc_bringup/report" "${bags[@]}" --labels "${labels[@]}" \
  --scenario "$scenario" --out "$run/report" || exit 1
echo "compare_paper: done in $((SECONDS - t0)) s; report: $run/report/report.md" >&2
echo "$run/report/report.md"
