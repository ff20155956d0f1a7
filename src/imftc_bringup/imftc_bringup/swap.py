"""Swap the observer that feeds the controller while the graph runs (ROS 2 lifecycle).

    swap_observer.sh NAME [--timeout S]     (NAME: a registered observer, lo, ekf, mras)

Deactivates the active observer node (observer_<name>), then activates the one asked for
through their standard lifecycle services (<node>/get_state, <node>/change_state). The observer
nodes hand over at a step boundary (see imftc_observers.observer_node); the tool reports the step
at which the new observer took over. Exit codes: 0 swapped or already active, 1 the graph does not
answer, 2 bad arguments (unknown observer name).
"""
from __future__ import annotations

import argparse
import sys
import time


def main(argv=None) -> int:  # noqa: C901 (one linear sequence)
    ap = argparse.ArgumentParser(prog='swap_observer.sh', description=__doc__.splitlines()[0])
    ap.add_argument('observer', help='the registered observer to activate (lo, ekf, mras)')
    ap.add_argument('--timeout', type=float, default=10.0, help='s to wait for each answer')
    argv = sys.argv[1:] if argv is None else argv
    ros_args = []
    if '--ros-args' in argv:
        i = argv.index('--ros-args')
        argv, ros_args = argv[:i], argv[i:]
    a = ap.parse_args(argv)
    from imftc_common import contract as C
    from imftc_observers.registry import name_error, observer_types
    err = name_error(a.observer)
    if err:
        print(f'swap_observer: {err}', file=sys.stderr)
        return 2
    import rclpy
    from imftc_common.node_main import close_node
    from lifecycle_msgs.msg import State, Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    rclpy.init(args=['swap_observer'] + ros_args)
    node = rclpy.create_node('swap_observer')
    from imftc_common.node_main import make_executor
    ex = make_executor()
    ex.add_node(node)
    handover = {}
    dec = C.codec(C.HANDOVER)

    def on_handover(data):
        _stamp, vals, frame = dec.decode(bytes(data))
        handover['k'] = int(vals[C.HANDOVER.idx.next_step])
        handover['from'] = frame

    node.create_subscription(C.msg_class(C.HANDOVER.type_name), C.HANDOVER.name, on_handover,
                             C.qos_profile(), raw=True)

    def call(client, request, what):
        if not client.wait_for_service(timeout_sec=a.timeout):
            raise RuntimeError(f'no answer from {client.srv_name} within {a.timeout:.0f} s '
                               '(is the graph running in this ROS_DOMAIN_ID?)')
        future = client.call_async(request)
        deadline = time.monotonic() + a.timeout
        while not future.done():
            if time.monotonic() > deadline:
                raise RuntimeError(f'{what}: no response within {a.timeout:.0f} s')
            ex.spin_once(timeout_sec=0.05)
        return future.result()

    code = 0
    try:
        names = {o: f'observer_{o}' for o in observer_types()}
        states = {}
        for o, n in names.items():
            r = call(node.create_client(GetState, f'/{n}/get_state'), GetState.Request(),
                     f'{n} get_state')
            states[o] = r.current_state.id
        target = a.observer
        if states[target] == State.PRIMARY_STATE_ACTIVE:
            print(f'swap_observer: {target} is already active')
            return 0
        old = [o for o, s in states.items() if s == State.PRIMARY_STATE_ACTIVE]

        def transition(observer, tid, verb):
            req = ChangeState.Request()
            req.transition.id = tid
            r = call(node.create_client(ChangeState, f'/{names[observer]}/change_state'), req,
                     f'{verb} {names[observer]}')
            if not r.success:
                raise RuntimeError(f'{names[observer]} refused to {verb}')
        for o in old:   # deactivate first: the hand-over is published at this transition
            transition(o, Transition.TRANSITION_DEACTIVATE, 'deactivate')
        transition(target, Transition.TRANSITION_ACTIVATE, 'activate')
        deadline = time.monotonic() + a.timeout
        while old and 'k' not in handover and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        at = f" at step {handover['k']}" if 'k' in handover else ''
        print(f"swap_observer: {'/'.join(old) or 'none'} -> {target}{at}")
    except Exception as e:
        print(f'swap_observer: {e}', file=sys.stderr)
        code = 1
    finally:
        close_node(node)
    return code


if __name__ == '__main__':
    sys.exit(main())
