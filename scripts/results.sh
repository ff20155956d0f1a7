#!/usr/bin/env bash
# Regenerate docs/results.md: paper.yaml and paper_dynamics_fault.yaml x every registered observer x FTC on/off
# (monolithic simulator in-process, 2 worker processes), metrics via imftc_bringup.report,
# acceptance checks (PASS/FAIL) and the Ts-halving check (paper.yaml at Ts = 100 us).
#   scripts/results.sh [--out FILE] [--workers N] [--no-ts-check] [--keep-bags DIR] [--issue8]
# Takes ~3 min on 2 cores. Details: src/imftc_bringup/imftc_bringup/results.py.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/env.sh
source "$ROOT/scripts/env.sh" || exit 1
cd "$ROOT" || exit 1
exec python -m imftc_bringup.results "$@"
