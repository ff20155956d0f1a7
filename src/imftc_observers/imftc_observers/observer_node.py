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

from rclpy.lifecycle import LifecycleNode
from rclpy.lifecycle import TransitionCallbackReturn as Ret

from imftc_common import contract as C
from imftc_common import topology as T
from imftc_common.lockstep import Lockstep, NodeFailure
from imftc_common.node_main import ConfigError, param, run
from imftc_observers.stages import ObserverStage

# Steps of inputs the standby observer keeps: a take-over starts at most one step after the
# newest input it has seen.
STANDBY_WINDOW = 64


class ObserverNode(LifecycleNode):
    """The observer's lifecycle node: activate/deactivate hand the estimation over."""

    def setup(self, scn):
        name = param(self, 'observer', '')
        if name not in C.OBSERVER_NAMES:
            raise ConfigError(f"parameter observer: unknown observer '{name}' "
                              f"(expected {' or '.join(repr(o) for o in C.OBSERVER_NAMES)})")
        active = param(self, 'active', True)
        self.observer = name
        self.Ts_ns = scn.run.Ts_ns
        self.stage = ObserverStage(scn, name)
        self.last_est = None
        self.ls = Lockstep(self, scn.run.Ts_ns, scn.run.n_steps, T.OBSERVER, self._compute,
                           frame_id=name, enabled=False, standby_window=STANDBY_WINDOW)
        qos = C.qos_profile()
        self.handover_pub = self.create_publisher(C.msg_class(C.HANDOVER.type_name),
                                                  C.HANDOVER.name, qos)
        self.handover_enc = C.codec(C.HANDOVER).encoder(name)
        self.handover_dec = C.codec(C.HANDOVER)
        self.pending = None          # the hand-over received, not yet taken
        self.want_active = False
        self.create_subscription(C.msg_class(C.HANDOVER.type_name), C.HANDOVER.name,
                                 self._on_handover, qos, raw=True)
        self.trigger_configure()
        if active:
            self.ls.enabled = True
            self.trigger_activate()
        return self.ls

    def _compute(self, k, vals):
        meas, volt, ftc = vals
        self.last_est = self.stage.step(meas, volt, ftc)
        return ((C.ESTIMATE.name, self.last_est),)

    def _take_over(self):
        vals, frame = self.pending
        self.pending = None
        k0 = int(vals[-1])
        if k0 > 0:
            self.stage.reset(vals[:-1])
        self.get_logger().info(f'active from step {k0} (hand-over from {frame})')
        self.ls.take_over(k0)

    def _on_handover(self, data):
        try:
            _stamp, vals, frame = C.decode_checked(C.HANDOVER, self.handover_dec, data)
        except C.ContractError as e:
            self.get_logger().error(f'refused hand-over: {e}')
            return
        if frame == self.observer:
            return
        self.pending = (vals, frame)
        if self.want_active and not self.ls.enabled:
            self._take_over()

    def on_activate(self, state):
        self.want_active = True
        if self.pending is not None:
            try:
                self._take_over()
            except NodeFailure as e:
                # rclpy turns an exception in a transition into ERROR and logs it only:
                # keep it for the runtime's poll, which stops the run naming this node.
                self.ls.failure = e
                return Ret.FAILURE
        return super().on_activate(state)

    def on_deactivate(self, state):
        self.want_active = False
        if self.ls.enabled:
            k0 = self.ls.stand_by()
            est = self.last_est if self.last_est is not None else (0.0,) * len(C.ESTIMATE.fields)
            self.handover_pub.publish(self.handover_enc.encode(k0 * self.Ts_ns,
                                                               est + (float(k0),)))
            self.get_logger().info(f'deactivated before step {k0}')
        return super().on_deactivate(state)



NodeClass = ObserverNode


def setup(node, scn):
    return node.setup(scn)


def main(argv=None):
    sys.exit(run('observer', sys.modules[__name__], argv))
