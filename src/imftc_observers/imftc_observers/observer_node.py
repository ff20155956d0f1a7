"""Observer node (LO or EKF) as a ROS 2 lifecycle node, so the observer can be swapped at runtime.

Both observer nodes run; only the ACTIVE one computes and publishes /observer/estimate. A swap is
two lifecycle transitions (scripts/swap_observer.sh):

* ``deactivate`` on the active observer: it stops before its next step and publishes a
  hand-over (/observer/handover) with its last estimate and the first step it did not compute;
* ``activate`` on the other: it takes the hand-over (received before or after its activation),
  resets its filter to that estimate (bumpless) and computes from exactly that step on.

So every step is estimated exactly once, at a step boundary; the estimate's frame_id names the
observer that made it. While inactive, a node follows the published estimates (to know the step
and to end with the run) and keeps only the inputs of steps not yet estimated.
"""
from __future__ import annotations

import sys

from imftc_common import contract as C
from imftc_common.lockstep import Input, Lockstep
from imftc_common.node_main import ConfigError, param, run
from imftc_observers.stages import ObserverStage


def setup(node, scn):
    from rclpy.lifecycle import TransitionCallbackReturn
    name = param(node, 'observer', '')
    if name not in C.OBSERVER_NAMES:
        raise ConfigError(f"parameter observer: unknown observer '{name}' "
                          "(expected 'lo' or 'ekf')")
    active = param(node, 'active', True)
    stage = ObserverStage(scn, name)
    N = scn.run.n_steps
    last = {'est': None}

    def compute(k, vals):
        meas, volt, ftc = vals
        est = stage.step(meas, volt, ftc)
        last['est'] = est
        return ((C.ESTIMATE.name, est),)

    ls = Lockstep(node, scn.run.Ts_ns, N,
                  [Input(C.CURRENT_MEASURED), Input(C.VOLTAGE, lag=1, initial=(0.0, 0.0, 0.0)),
                   Input(C.FTC, lag=1, initial=(0.0,) * len(C.FTC.fields))],
                  [C.ESTIMATE], compute, frame_id=name)
    ls.enabled = False
    qos = C.qos_profile()
    handover_pub = node.create_publisher(C.msg_class(C.HANDOVER.type_name), C.HANDOVER.name, qos)
    handover_enc = C.codec(C.HANDOVER).encoder(name)
    est_dec = C.codec(C.ESTIMATE)
    ho_dec = C.codec(C.HANDOVER)
    pending = {'handover': None, 'want_active': False}

    def prune(below: int) -> None:
        ls.next_k = max(ls.next_k, below)
        for buf in ls.buffers:
            for k in [k for k in buf if k < ls.next_k]:
                del buf[k]

    def on_estimate(data):
        try:
            stamp, _vals, frame = C.decode_checked(C.ESTIMATE, est_dec, data)
        except C.ContractError as e:
            node.get_logger().error(f'refused estimate: {e}')
            return
        k = stamp // scn.run.Ts_ns
        if not ls.enabled:
            prune(k + 1)
            if k >= N:
                ls.done = True

    def take_over():
        ho = pending['handover']
        pending['handover'] = None
        vals, frame = ho
        k0 = int(vals[-1])
        if k0 > 0:
            stage.reset(vals[:-1])
        prune(k0)
        ls.next_k = k0
        ls.enabled = True
        node.get_logger().info(f'active from step {k0} (hand-over from {frame})')
        ls.last_progress = __import__('time').monotonic()
        ls._advance()

    def on_handover(data):
        try:
            _stamp, vals, frame = C.decode_checked(C.HANDOVER, ho_dec, data)
        except C.ContractError as e:
            node.get_logger().error(f'refused hand-over: {e}')
            return
        if frame == name:
            return
        pending['handover'] = (vals, frame)
        if pending['want_active'] and not ls.enabled:
            take_over()

    node.create_subscription(C.msg_class(C.ESTIMATE.type_name), C.ESTIMATE.name, on_estimate,
                             qos, raw=True)
    ls.own_subscriptions[C.ESTIMATE.name] = 1
    node.create_subscription(C.msg_class(C.HANDOVER.type_name), C.HANDOVER.name, on_handover,
                             qos, raw=True)

    def on_activate(state):
        pending['want_active'] = True
        if pending['handover'] is not None:
            take_over()
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(state):
        pending['want_active'] = False
        if ls.enabled:
            ls.enabled = False
            k0 = ls.next_k
            est = last['est'] if last['est'] is not None else (0.0,) * len(C.ESTIMATE.fields)
            handover_pub.publish(handover_enc.encode(k0 * scn.run.Ts_ns, est + (float(k0),)))
            node.get_logger().info(f'deactivated before step {k0}')
        return TransitionCallbackReturn.SUCCESS

    node.hooks = {'activate': on_activate, 'deactivate': on_deactivate}
    node.trigger_configure()
    if active:
        ls.enabled = True
        node.trigger_activate()
    return ls, False, None


def _node_class():
    from rclpy.lifecycle import LifecycleNode

    class ObserverNode(LifecycleNode):
        """Lifecycle node whose activate/deactivate transitions run the hand-over hooks."""

        hooks = {}

        def on_activate(self, state):
            return self.hooks['activate'](state)

        def on_deactivate(self, state):
            return self.hooks['deactivate'](state)

    return ObserverNode


def main(argv=None):
    sys.exit(run('observer', setup, argv, node_class=_node_class()))
