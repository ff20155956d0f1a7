#!/usr/bin/env bash
# Compare recorded runs (graph recorder or monolithic simulator bags): metrics + figures.
#   scripts/report.sh BAG... --out DIR [--fault-time T] [--labels L...] [--threshold A]
#                     [--scenario FILE] [--quiet]
# Writes DIR/report.md, DIR/metrics.csv, DIR/metrics.json and DIR/fig_*.png (paper Figs. 2-5
# style). A missing bag, a non-MCAP file or a bag without a needed topic: one line on stderr,
# exit code 2. Metric definitions: src/imftc_bringup/imftc_bringup/report.py (module docstring).
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/env.sh
source "$ROOT/scripts/env.sh" || exit 1
exec "$ROOT/ros_ws/install/imftc_bringup/lib/imftc_bringup/report" "$@"
