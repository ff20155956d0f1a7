#!/usr/bin/env bash
# Issue 8 evaluation (FTC without an oracle): parameter mismatch through zero speed, unknown
# fault tones, the paper scenario; each faulty run against a fault-free twin (same seed).
#   scripts/robustness.sh [--cases mismatch,tones,paper] [--seeds 1,2,3,4,5] [--workers N]
# Details: src/imftc_bringup/imftc_bringup/robustness.py.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/env.sh
source "$ROOT/scripts/env.sh" || exit 1
cd "$ROOT" || exit 1
exec python -m imftc_bringup.robustness "$@"
