#!/usr/bin/env bash
# Soak benchmark (issue 10): a long graph run, RSS and open fds of every node sampled from /proc.
#   scripts/bench_soak.sh [--steps 1000000] [--observer ekf] [--period 5] [--warmup STEPS]
#                         [--placement P] [--csv FILE] [--dir DIR] [--keep-bag]
# Prints per node the RSS/fd growth after the warm-up (targets: <= 5 %, 0). ~25 min for 1 M steps.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/env.sh" || exit 1
exec python -m imftc_bringup.bench_soak "$@"
