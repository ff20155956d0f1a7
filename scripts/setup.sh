#!/usr/bin/env bash
# One idempotent set-up step: virtual environment with pinned dependencies + colcon build.
# Called by every other script; safe to run again (it only redoes what changed).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
PY="${PYTHON:-python3}"
stamp_of() { cat "$ROOT/requirements.txt" "$ROOT/constraints.txt" | sha256sum | cut -c1-16; }
if [ ! -x "$VENV/bin/python" ]; then
  echo "setup: creating virtual environment $VENV" >&2
  "$PY" -m venv "$VENV"
fi
want="$(stamp_of)"
if [ "$(cat "$VENV/.imftc-deps" 2>/dev/null)" != "$want" ]; then
  echo "setup: installing pinned dependencies (requirements.txt, constraints.txt)" >&2
  "$VENV/bin/python" -m pip install -q --upgrade pip >&2
  "$VENV/bin/python" -m pip install -q -r "$ROOT/requirements.txt" -c "$ROOT/constraints.txt" >&2
  echo "$want" > "$VENV/.imftc-deps"
fi
src_stamp="$(cd "$ROOT" && find src -name 'setup.py' -o -name 'setup.cfg' -o -name 'package.xml' \
  | sort | xargs cat | sha256sum | cut -c1-16)"
if [ "$(cat "$ROOT/ros_ws/install/.imftc-build" 2>/dev/null)" != "$src_stamp" ]; then
  echo "setup: colcon build (ros_ws)" >&2
  ( cd "$ROOT/ros_ws" && AMENT_PREFIX_PATH="$VENV" PATH="$VENV/bin:$PATH" \
      "$VENV/bin/colcon" build --base-paths ../src --symlink-install \
      --event-handlers console_direct- >&2 )
  echo "$src_stamp" > "$ROOT/ros_ws/install/.imftc-build"
fi
