#!/usr/bin/env bash
# Turn a bag cut short (recorder killed, disk full) into a finalised one with every complete step:
#   scripts/bag_recover.sh BAG [--out FIXED] [--complete-only]
# Exit 0 recovered, 1 nothing to recover, 2 bad input. See imftc_bringup/bag_recover.py.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/env.sh" || exit 1
exec "$ROOT/ros_ws/install/imftc_bringup/lib/imftc_bringup/bag_recover" "$@"
