#!/usr/bin/env bash
# Swap the observer feeding the controller while the graph runs: scripts/swap_observer.sh NAME (lo, ekf, mras)
# (same ROS_DOMAIN_ID as the running graph).
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/env.sh" || exit 1
exec "$ROOT/ros_ws/install/imftc_bringup/lib/imftc_bringup/swap_observer" "$@"
