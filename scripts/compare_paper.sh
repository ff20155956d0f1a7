#!/usr/bin/env bash
# The main job: the paper's comparison, LO-FTC vs EKF-FTC, through the ROS 2 node graph.
#   scripts/compare_paper.sh [--scenario FILE] [--no-baselines]
# Runs the scenario (default ros_ws/scenarios/paper.yaml) through two isolated graphs in
# parallel (two ROS domains), records both bags, adds FTC-off baselines from the monolithic
# simulator (bitwise the same computation as the graph: tests/graph), and writes the report
# into a new folder ros_ws/runs/<scenario>-<time>/. Installs everything on first use.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
scenario="$ROOT/ros_ws/scenarios/paper.yaml"; baselines=1
while [ $# -gt 0 ]; do
  case "$1" in
    --scenario) scenario=${2:-}; shift 2 ;;
    --no-baselines) baselines=0; shift ;;
    *) echo "compare_paper: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
[ -f "$scenario" ] || { echo "compare_paper: scenario file not found: $scenario" >&2; exit 2; }
scenario=$(readlink -f "$scenario")
source "$ROOT/scripts/env.sh" || exit 1
source "$ROOT/scripts/lib.sh"
name=$(basename "$scenario" .yaml)
run="$ROOT/ros_ws/runs/$name-$(date +%Y%m%d-%H%M%S)"; mkdir -p "$run"
trap 'echo "compare_paper: interrupted, stopping" >&2; imftc_stop_all 6; exit 130' INT TERM
t0=$SECONDS
base=${ROS_DOMAIN_ID:-42}
echo "compare_paper: $name through the node graph, LO-FTC (domain $((base + 1))) and EKF-FTC (domain $((base + 2))) in parallel -> $run" >&2
for i in 1 2; do
  obs=$([ $i = 1 ] && echo lo || echo ekf)
  imftc_start "graph_$obs" "$run/$obs-ftc.out" env ROS_DOMAIN_ID=$((base + i)) \
    bash "$ROOT/scripts/run_graph.sh" --scenario "$scenario" --observer $obs --out "$run/$obs-ftc.mcap"
done
if [ $baselines = 1 ]; then   # FTC-off references, one after the other, beside the graphs
  imftc_start baselines "$run/baselines.out" bash -c "
    python -m imftc_bringup.sim --scenario '$scenario' --observer lo --no-ftc --out '$run/lo-noftc.mcap' --quiet &&
    python -m imftc_bringup.sim --scenario '$scenario' --observer ekf --no-ftc --out '$run/ekf-noftc.mcap' --quiet"
fi
last=""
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
  p=""
  for obs in lo ekf; do
    q=$(cat "$run/$obs-ftc.logs/"*.log 2>/dev/null | grep -o 'progress: t = [0-9.]*' | tail -1 | cut -d' ' -f4)
    p="$p  $obs-ftc t = ${q:-0} s"
  done
  if [ "$p" != "$last" ]; then echo "compare_paper: $((SECONDS - t0)) s:$p" >&2; last=$p; fi
  sleep 1
done
IMFTC_PIDS=()
bags=("$run/lo-ftc.mcap" "$run/ekf-ftc.mcap"); labels=(LO-FTC EKF-FTC)
if [ $baselines = 1 ]; then bags+=("$run/lo-noftc.mcap" "$run/ekf-noftc.mcap"); labels+=("LO (FTC off, sim)" "EKF (FTC off, sim)"); fi
"$ROOT/ros_ws/install/imftc_bringup/lib/imftc_bringup/report" "${bags[@]}" --labels "${labels[@]}" \
  --scenario "$scenario" --out "$run/report" || exit 1
echo "compare_paper: done in $((SECONDS - t0)) s; report: $run/report/report.md" >&2
echo "$run/report/report.md"
