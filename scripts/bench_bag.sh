#!/usr/bin/env bash
# Bag I/O speed: BagWriter/BagReader against mcap's Writer/SeekingReader on the same payloads:
#   scripts/bench_bag.sh [--steps N] [--repeat R]     (default 20,000 steps = 200,000 messages)
# Prints one line per variant: best and median of R runs. Details: imftc_bringup/bench_bag.py.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/env.sh
source "$ROOT/scripts/env.sh" || exit 1
cd "$ROOT" || exit 1
exec python -m imftc_bringup.bench_bag "$@"
