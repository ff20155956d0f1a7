"""Observer node (LO or EKF) as a ROS 2 lifecycle node, so the observer can be swapped at runtime.

Both observer nodes run; only the ACTIVE one computes and publishes /observer/estimate. A swap is
two lifecycle transitions (scripts/swap_observer.sh):

* ``deactivate`` on the active observer: it stops before its next step and publishes a
  hand-over (/observer/handover) with its last estimate and the first step it did not compute;
* ``activate`` on the other: it takes the hand-over (received before or after its activation),
  resets its filter to that estimate (bumpless) and computes from exactly that step on.

So every step is estimated exactly once, at a step boundary; the estimate's frame_id names the
observer that made it. While inactive, a node keeps the inputs of the most recent steps only, and
ends with the run once every input has delivered the last step.
"""
from __future__ import annotations

import sys

from imftc_common import contract as C
from imftc_common.lockstep import Input, Lockstep
from imftc_common.node_main import ConfigError, param, run
from imftc_observers.stages import ObserverStage

STANDBY_WINDOW = 64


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
    # Standby: keep the inputs of the last STANDBY_WINDOW steps (a take-over starts at most one
    # step after the newest input), and end with the run once every input delivered step N.
    ls.standby_window = STANDBY_WINDOW

    def standby_idle():
        if not ls.enabled and min(k - i.lag for k, i in zip(ls.last_standby, ls.inputs)) >= N:
            ls.done = True
    qos = C.qos_profile()
    handover_pub = node.create_publisher(C.msg_class(C.HANDOVER.type_name), C.HANDOVER.name, qos)
    handover_enc = C.codec(C.HANDOVER).encoder(name)
    ho_dec = C.codec(C.HANDOVER)
    pending = {'handover': None, 'want_active': False}

    def take_over():
        ho = pending['handover']
        pending['handover'] = None
        vals, frame = ho
        k0 = int(vals[-1])
        if k0 > 0:
            stage.reset(vals[:-1])
        ls._prune(k0)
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
    return ls, False, standby_idle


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
