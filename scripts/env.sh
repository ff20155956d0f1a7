# Sourced by the scripts: the project's environment (venv, colcon install, private ROS domain).
# Usage: source scripts/env.sh   (runs scripts/setup.sh first, which is idempotent)
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh" || return 1
export VIRTUAL_ENV="$ROOT/.venv"
export PATH="$VIRTUAL_ENV/bin:$PATH"
# colcon's setup scripts reference unset variables: source them without `set -u`.
_imftc_u=$(set +o | grep nounset); set +u
export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
# shellcheck disable=SC1091
COLCON_CURRENT_PREFIX="$ROOT/ros_ws/install" . "$ROOT/ros_ws/install/local_setup.sh"
eval "$_imftc_u"; unset _imftc_u
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# Localhost-only discovery by default: in the host network namespace Fast DDS would otherwise
# multicast discovery on the external interface. Multi-host runs opt in (docs/multihost.md).
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-42}"
# Fast DDS participant lease 3 s instead of 20 s: a killed process leaves discovery quickly
# (observer fail-over, docs/architecture.md). A profile file of your own takes precedence.
export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$ROOT/ros_ws/params/fastdds.xml}"
export IMFTC_ROOT="$ROOT"
# numba's on-disk cache of the compiled kernels (cache=True), per checkout: a second run and
# every node process load the machine code instead of compiling it (docs/performance.md). The
# kernels live in $NUMBA_CACHE_DIR/imftc-<stamp of their sources> (imftc_common/jit_cache.py),
# filled here once per kernel change: ~15 s on a fresh machine, so that no node and no script
# run of the checkout compiles (a cold graph start would). A failed warm-up says so in one line.
export NUMBA_CACHE_DIR="${NUMBA_CACHE_DIR:-$ROOT/.numba_cache}"
_imftc_cache="$(python -m imftc_common.jit_cache)"
if [ -n "$_imftc_cache" ] && [ ! -e "$_imftc_cache/.imftc-warm" ]; then
  echo "env: compiling the numba kernels into $_imftc_cache (once per kernel change)" >&2
  _imftc_t=$SECONDS
  mkdir -p "$_imftc_cache"
  if python -m imftc_bringup.fused 2> "$_imftc_cache/warm-up.log"; then
    touch "$_imftc_cache/.imftc-warm"
    echo "env: kernels compiled in $((SECONDS - _imftc_t)) s" >&2
  else
    echo "env: kernel warm-up failed (log: $_imftc_cache/warm-up.log)" >&2
  fi
  unset _imftc_t
fi
unset _imftc_cache
export PYTHONUNBUFFERED=1
