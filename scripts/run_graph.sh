#!/usr/bin/env bash
# Run the drive as a ROS 2 node graph and record it to an MCAP bag.
#   scripts/run_graph.sh --scenario FILE --observer NAME (a registered observer: lo, ekf, mras) [--no-ftc] --out BAG [--realtime F]
#                        [--placement all|none|GROUPS] [--wrap NODE=COMMAND ...] [--quiet]
#                        [--no-failover] [--logs DIR] [--foxglove [PORT]] [--foxglove-host HOST] [--foxglove-rate HZ]
# --foxglove: serve the run live to Foxglove (default ws://127.0.0.1:8765; README).
# --placement: which nodes share a process (default all: one component container; none: one
# process per node; GROUPS e.g. plant+fault_injector+ev,observer_lo+observer_ekf+controller,recorder).
# --wrap runs the process holding NODE under a command prefix, e.g. --wrap plant="ip netns exec
# hostA" to put it on another (network-namespace) host: docs/multihost.md.
# Shows progress, stops every process it started (also on Ctrl-C), exits non-zero naming the
# node(s) that failed. ROS_DOMAIN_ID / ROS_AUTOMATIC_DISCOVERY_RANGE are taken from the
# environment (default: domain 42, LOCALHOST). Details: imftc_bringup/run_graph.py.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/env.sh
source "$ROOT/scripts/env.sh" || exit 1
exec python -m imftc_bringup.run_graph "$@"
