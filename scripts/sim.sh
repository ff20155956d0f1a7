#!/usr/bin/env bash
# Monolithic reference simulator (the oracle of the graph):
#   scripts/sim.sh --scenario FILE --observer NAME (a registered observer: lo, ekf, mras) [--no-ftc] --out RUN.mcap
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/env.sh" || exit 1
exec "$ROOT/ros_ws/install/imftc_bringup/lib/imftc_bringup/sim" "$@"
