#!/usr/bin/env bash
# Re-run an observer offline on a bag's recorded measured currents, voltages and FTC corrections;
# NEW.mcap = the original bag with /observer/estimate replaced by the new observer's estimates.
#   scripts/reobserve.sh BAG --observer NAME --out NEW.mcap   (NAME: a registered observer)
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
usage() { echo "usage: reobserve.sh BAG --observer NAME --out NEW.mcap" >&2; exit 2; }
bag=""; observer=""; out=""
while [ $# -gt 0 ]; do
  case "$1" in
    --observer) observer=${2:-}; shift 2 ;;
    --out) out=${2:-}; shift 2 ;;
    -h|--help) usage ;;
    -*) echo "reobserve: unknown argument '$1'" >&2; usage ;;
    *) bag=$1; shift ;;
  esac
done
[ -n "$bag" ] && [ -n "$observer" ] && [ -n "$out" ] || usage
source "$ROOT/scripts/env.sh" || exit 1
python -m imftc_bringup.observer_arg reobserve "$observer" || exit 2
[ -f "$bag" ] || { echo "reobserve: bag not found: $bag" >&2; exit 2; }
source "$ROOT/scripts/lib.sh"
work="${out%.mcap}.logs"; rm -rf "$work"; mkdir -p "$work"; trap "imftc_stop_all 5" EXIT
# the bag's scenario, next to the logs (the nodes read it; nothing is left in /tmp)
scenario=$(python -m imftc_bringup.bagtools scenario "$bag" "$work") || exit 2
trap 'echo "reobserve: interrupted" >&2; exit 130' INT TERM
inst="$ROOT/ros_ws/install"; params="$ROOT/ros_ws/params/graph.yaml"
common=(--params-file "$params" -p "scenario:=$scenario")
imftc_start recorder "$work/recorder.log" "$inst/imftc_bringup/lib/imftc_bringup/recorder_node" \
  --ros-args -r __node:=recorder "${common[@]}" -p "out:=$work/estimate.mcap" -p "topics:=[/observer/estimate]"
# the observer publishes only when the recorder and the replayer (its answer subscriber) match
imftc_start observer "$work/observer.log" "$inst/imftc_observers/lib/imftc_observers/observer_node" \
  --ros-args -r "__node:=observer_$observer" "${common[@]}" -p "observer:=$observer" -p active:=true -p min_subscribers:=2
# the replayer paces the run: its progress (steps, steps/s, ETA) goes to this script's stderr
# (fd 3), its log to the log file
exec 3>&2
imftc_start replayer "$work/replayer.log" "$inst/imftc_bringup/lib/imftc_bringup/replayer_node" \
  "$bag" --lockstep --progress-fd 3 --label "reobserve $observer" \
  --wait-ready "observer_$observer" recorder \
  --topics /motor/current_measured /control/voltage /control/ftc --ros-args -r __node:=replayer
echo "reobserve: $observer on $(basename "$bag") ..." >&2
while kill -0 "${IMFTC_PIDS[0]}" 2>/dev/null; do
  for i in 1 2; do
    if ! kill -0 "${IMFTC_PIDS[$i]}" 2>/dev/null; then
      wait "${IMFTC_PIDS[$i]}"; rc=$?
      if [ $rc -ne 0 ]; then
        echo "reobserve: ${IMFTC_NAMES[$i]} failed ($rc): $(tail -n 1 "$work/${IMFTC_NAMES[$i]}.log")" >&2; exit 1
      fi
    fi
  done
  sleep 0.2
done
wait "${IMFTC_PIDS[0]}"; rc=$?
[ $rc -eq 0 ] || { echo "reobserve: recorder failed ($rc): $(tail -n 1 "$work/recorder.log")" >&2; exit 1; }
python -m imftc_bringup.bagtools merge "$bag" "$work/estimate.mcap" "$out" /observer/estimate || exit 1
