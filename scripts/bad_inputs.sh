#!/usr/bin/env bash
# Rerun every test that checks a response to a bad input and write the table they produce:
#   scripts/bad_inputs.sh [--out FILE]        (default docs/bad_inputs.md)
# Rows come from the tests themselves (tests/conftest.py: bad_inputs fixture), each added once
# its assertions have passed; the file is written only if every one of these tests passed.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out="$ROOT/docs/bad_inputs.md"
while [ $# -gt 0 ]; do
  case "$1" in
    --out) out=${2:-}; shift 2 ;;
    *) echo "bad_inputs: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
tmp=$(mktemp); trap 'rm -f "$tmp"' EXIT
IMFTC_BAD_INPUTS_TABLE="$tmp" bash "$ROOT/scripts/test.sh" \
  tests/unit/test_bag_recover.py tests/graph/test_fuzz.py tests/graph/test_recover.py \
  tests/graph/test_disk_full.py tests/graph/test_bad_inputs.py tests/graph/test_failover.py \
  tests/graph/test_chaos.py tests/graph/test_swaps.py || {
  echo "bad_inputs: some tests failed: $out left unchanged" >&2; exit 1; }
cp "$tmp" "$out"
echo "bad_inputs: $(grep -cE '^\| (file|argument|message|signal) ' "$out") rows -> $out" >&2
