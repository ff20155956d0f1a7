#!/usr/bin/env bash
# Per-step cost of the plant and fault-injector stages (Python API, bare kernels, kernels in a
# compiled loop), on the inputs of a recorded run:
#   scripts/bench_plant.sh [--scenario FILE] [--steps N] [--from-k K] [--repeat R] [--cpu]
# One line per figure: '<what>: best X us/step, median Y (runs ...)'. Details:
# imftc_bringup/bench_plant.py.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/env.sh
source "$ROOT/scripts/env.sh" || exit 1
cd "$ROOT" || exit 1
exec python -m imftc_bringup.bench_plant "$@"
