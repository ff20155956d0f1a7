#!/usr/bin/env bash
# Replay a bag's messages with their stamps:
#   scripts/replay.sh BAG [--rate R | --lockstep] [--topics T ...] [--foxglove [PORT]]
# --foxglove: serve the replay live to Foxglove (default ws://127.0.0.1:8765; README).
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/env.sh" || exit 1
exec "$ROOT/ros_ws/install/imftc_bringup/lib/imftc_bringup/replayer_node" "$@"
