#!/usr/bin/env bash
# Run the drive as a ROS 2 node graph (one process per node) and record it to an MCAP bag.
#   scripts/run_graph.sh --scenario FILE --observer lo|ekf [--no-ftc] --out BAG [--realtime F]
#                        [--wrap NODE=COMMAND ...]
# --wrap runs a node under a command prefix, e.g. --wrap plant="ip netns exec hostA" to put it on
# another (network-namespace) host: docs/multihost.md.
# Shows progress, stops every node it started (also on Ctrl-C), exits non-zero naming the node
# that failed. ROS_DOMAIN_ID / ROS_AUTOMATIC_DISCOVERY_RANGE are taken from the environment
# (default: domain 42, LOCALHOST).
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
usage() { echo "usage: run_graph.sh --scenario FILE --observer lo|ekf [--no-ftc] --out BAG [--realtime FACTOR]" >&2; exit 2; }
scenario=""; observer=""; ftc=true; out=""; realtime=0.0; quiet=0; null=false; wraps=()
while [ $# -gt 0 ]; do
  case "$1" in
    --scenario) scenario=${2:-}; shift 2 ;;
    --observer) observer=${2:-}; shift 2 ;;
    --no-ftc) ftc=false; shift ;;
    --out) out=${2:-}; shift 2 ;;
    --realtime) realtime=${2:-}; shift 2 ;;
    --quiet) quiet=1; shift ;;
    --null) null=true; shift ;;   # benchmark baseline (scripts/bench_graph.sh)
    --wrap) wraps+=("${2:-}"); shift 2 ;;
    -h|--help) usage ;;
    *) echo "run_graph: unknown argument '$1'" >&2; usage ;;
  esac
done
[ -n "$scenario" ] && [ -n "$observer" ] && [ -n "$out" ] || usage
case "$observer" in lo|ekf) ;; *) echo "run_graph: unknown observer '$observer' (expected 'lo' or 'ekf')" >&2; exit 2 ;; esac
[ -f "$scenario" ] || { echo "run_graph: scenario file not found: $scenario" >&2; exit 2; }
[[ "$realtime" =~ ^[0-9]+([.][0-9]+)?$ ]] || { echo "run_graph: --realtime needs a number >= 0, got '$realtime'" >&2; exit 2; }
realtime=$(printf '%.6f' "$realtime")
# shellcheck source=scripts/env.sh
source "$ROOT/scripts/env.sh" || exit 1
source "$ROOT/scripts/lib.sh"
scenario=$(readlink -f "$scenario"); mkdir -p "$(dirname "$out")"; out=$(readlink -f "$out")
logs="${out%.mcap}.logs"; rm -rf "$logs"; mkdir -p "$logs"
params="$ROOT/ros_ws/params/graph.yaml"
inst="$ROOT/ros_ws/install"
wrap_of() {  # the --wrap prefix of node $1 (word-split on purpose)
  local w; for w in "${wraps[@]}"; do [ "${w%%=*}" = "$1" ] && echo "${w#*=}"; done; return 0
}
node() {  # name package executable extra-ros-args...
  local name=$1 pkg=$2 exe=$3; shift 3
  # shellcheck disable=SC2046
  imftc_start "$name" "$logs/$name.log" $(wrap_of "$name") "$inst/$pkg/lib/$pkg/$exe" --ros-args -r "__node:=$name" \
    --params-file "$params" -p "scenario:=$scenario" "$@" $( [ "$name" = recorder ] || echo -p null_compute:=$null )
}
finish() { imftc_stop_all 5; }
trap 'echo "run_graph: interrupted, stopping all nodes" >&2; finish; exit 130' INT TERM
t0=$SECONDS
[ $quiet = 1 ] || echo "run_graph: domain $ROS_DOMAIN_ID, scenario $(basename "$scenario"), observer $observer, ftc $ftc -> $out" >&2
node recorder imftc_bringup recorder_node -p "out:=$out"
node plant imftc_plant plant_node -p "realtime_factor:=$realtime" \
  -p "progress_period:=${IMFTC_PROGRESS_PERIOD:-2.0}" \
  -p "wait_ready:=[recorder,fault_injector,ev,controller,observer_lo,observer_ekf]"
node fault_injector imftc_plant fault_injector_node
node ev imftc_ev ev_node
node controller imftc_control controller_node -p "ftc:=$ftc"
for o in lo ekf; do
  active=false; [ "$o" = "$observer" ] && active=true
  node "observer_$o" imftc_observers observer_node -p "observer:=$o" -p "active:=$active"
done
last=""
finished=()
while true; do
  for i in "${!IMFTC_PIDS[@]}"; do
    pid=${IMFTC_PIDS[$i]}; name=${IMFTC_NAMES[$i]}
    [[ " ${finished[*]} " == *" $i "* ]] && continue
    if ! kill -0 "$pid" 2>/dev/null; then
      wait "$pid"; rc=$?
      if [ $rc -eq 0 ]; then
        finished+=("$i")
        [ "$name" = recorder ] || continue   # a node that completed its last step
        # the recorder has every step: the others finish on their own (bounded wait)
        deadline=$((SECONDS + 10))
        for p in "${IMFTC_PIDS[@]}"; do
          while kill -0 "$p" 2>/dev/null && [ $SECONDS -lt $deadline ]; do sleep 0.05; done
        done
        finish
        [ $quiet = 1 ] || echo "run_graph: done in $((SECONDS - t0)) s -> $out" >&2
        exit 0
      fi
      why=$(grep -v '^\s*$' "$logs/$name.log" | grep -iE "error|^$name|exception|Traceback" | tail -1)
      [ -n "$why" ] || why=$(tail -1 "$logs/$name.log")
      echo "run_graph: node '$name' exited with code $rc: ${why:-no output} (log: $logs/$name.log)" >&2
      finish
      exit 1
    fi
  done
  if [ $quiet = 0 ]; then
    p=$(grep -o 'progress: .*' "$logs/plant.log" 2>/dev/null | tail -1)
    if [ -n "$p" ] && [ "$p" != "$last" ]; then echo "run_graph: $p" >&2; last=$p; fi
  fi
  sleep 0.2
done
