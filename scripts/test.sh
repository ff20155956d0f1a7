#!/usr/bin/env bash
# The test command (README): installs everything (scripts/setup.sh via env.sh), then runs the
# unit tests (numerical core, no ROS) and the graph tests (real node processes, private domains).
#   scripts/test.sh [pytest args...]
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/env.sh" || exit 1
cd "$ROOT"
if [ $# -eq 0 ]; then set -- tests; fi
python -m pytest -q -p no:cacheprovider "$@"
