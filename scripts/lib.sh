# Shared shell helpers: process-group bookkeeping so that every process a script starts is
# stopped by it (normal end, failure, Ctrl-C, SIGTERM), with bounded waits.
IMFTC_PIDS=()
IMFTC_NAMES=()

imftc_start() {  # name logfile cmd... : start cmd in its own process group
  local name=$1 log=$2; shift 2
  setsid "$@" >"$log" 2>&1 < /dev/null &
  IMFTC_PIDS+=("$!"); IMFTC_NAMES+=("$name")
}

imftc_stop_all() {  # SIGINT every group, wait up to $1 s (default 5), then SIGKILL
  local grace=${1:-5} pid deadline
  for pid in "${IMFTC_PIDS[@]}"; do kill -INT -- "-$pid" 2>/dev/null || true; done
  deadline=$((SECONDS + grace))
  for pid in "${IMFTC_PIDS[@]}"; do
    while kill -0 "$pid" 2>/dev/null && [ $SECONDS -lt $deadline ]; do sleep 0.05; done
  done
  for pid in "${IMFTC_PIDS[@]}"; do kill -KILL -- "-$pid" 2>/dev/null || true; done
  wait 2>/dev/null || true
}
