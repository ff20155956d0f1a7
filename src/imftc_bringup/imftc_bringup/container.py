"""Component container: several of the graph's nodes in one process, on one executor.

    container --nodes plant,fault_injector,ev --ros-args --params-file P -p scenario:=S \
        -p plant:wait_ready:=[...] ...

ROS 2's manual composition in rclpy: each named node of ``topology.GRAPH`` is created as its own
rclpy node (own name, parameters, topics, QoS, ready barrier, stall detection, lifecycle
services) and all of them spin on one EventsExecutor; messages between them stay in the process
(Fast DDS intra-process delivery: about 4x less CPU per message than between processes, see
docs/performance.md). Parameters for one node are given node-qualified (``-p <node>:<param>:=``).
Exit codes as for a single node (0 done, 1 runtime failure naming the node, 2 bad
configuration); a failure of one node stops the process and the recorder, if composed here,
finalises its bag.
"""
from __future__ import annotations

import importlib
import sys

from imftc_common import topology as T
from imftc_common.node_main import run_nodes


def main(argv=None) -> int:
    argv = list(sys.argv if argv is None else argv)
    ros = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    own, ros_args = argv[1:ros], argv[ros:]
    if len(own) != 2 or own[0] != '--nodes' or not own[1]:
        print('container: usage: container --nodes NAME[,NAME...] --ros-args ...', file=sys.stderr)
        return 2
    names = own[1].split(',')
    unknown = [n for n in names if n not in T.BY_NAME]
    if unknown or len(set(names)) != len(names):
        print(f"container: unknown or repeated node(s) {', '.join(unknown or names)} "
              f"(nodes: {', '.join(T.BY_NAME)})", file=sys.stderr)
        return 2
    instances = [(n, importlib.import_module(T.BY_NAME[n].role.module)) for n in names]
    return run_nodes(instances, [argv[0]] + ros_args)


if __name__ == '__main__':
    sys.exit(main())
