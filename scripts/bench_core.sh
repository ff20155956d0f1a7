#!/usr/bin/env bash
# Closed-loop throughput of the numerical core (monolithic simulator, no recording):
#   scripts/bench_core.sh [--scenario FILE] [--seconds S] [--repeat R] [--cpu] [--profile]
# Prints exactly three lines: 'plant alone: N steps/s', 'lo loop: N steps/s',
# 'ekf loop: N steps/s' (paper scenario, 2.5 s simulated, best of 3; target >= 20000 with EKF).
# --profile adds a cProfile of one EKF loop on stderr. Details: imftc_bringup/bench_core.py.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/env.sh
source "$ROOT/scripts/env.sh" || exit 1
cd "$ROOT" || exit 1
exec python -m imftc_bringup.bench_core "$@"
