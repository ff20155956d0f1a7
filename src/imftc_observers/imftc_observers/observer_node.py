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

Fail-over (parameter ``failover``, default true; ``run_graph.sh --no-failover`` turns it off):
when the active observer stops, the standby takes over without operator action, bumplessly, at
the first step the stopped one did not publish:

* it raised: it publishes a hand-over marked ``failover`` (its last estimate, the step it could
  not compute) and retires; the standby takes over at once, as after a swap;
* its process died (killed, or it raised while composed with nothing else): run_graph notices
  and sends SIGUSR1 to the standby's process (``node_main``: ``fail_over()`` of its nodes). The
  standby has followed the published estimates (it subscribes to them only where run_graph's
  placement gives an observer a process of its own, parameter ``follow_estimates``: composed
  with others, a process death takes both observers, and the delivery would be wasted);
  it takes over at the step after the last one the controller answered (the last FTC record it
  holds) from the last estimate it holds, computing silently any step in between from its
  buffered inputs (the estimate of a step can reach the controller and not the standby).

An observer that has seen the other fail does not hand over again: its own failure stops the run
(both gone).
"""
from __future__ import annotations

import sys

from rclpy.lifecycle import LifecycleNode
from rclpy.lifecycle import TransitionCallbackReturn as Ret

from imftc_common import contract as C
from imftc_common import topology as T
from imftc_common.lockstep import STANDBY_WINDOW, Lockstep, NodeFailure
from imftc_common.node_main import ConfigError, param, run
from imftc_observers.registry import name_error
from imftc_observers.schema import load_scenario  # noqa: F401  (node_main's loader)
from imftc_observers.stages import ObserverStage

# Steps of the active observer's estimates the standby keeps to re-send after a fail-over (the
# recorder can lag the controller by this much: ~150 steps measured on a loaded machine).
RESEND_WINDOW = 2048
# the hand-over record by name: an estimate (its fields), then next_step and failover
_H = C.HANDOVER.idx
_HANDOVER_OF = C.HANDOVER.put(*C.ESTIMATE.fields, 'next_step', 'failover')
_EST_OF_HANDOVER = C.HANDOVER.take(*C.ESTIMATE.fields)


class ObserverNode(LifecycleNode):
    """The observer's lifecycle node: activate/deactivate hand the estimation over."""

    def setup(self, scn):
        name = param(self, 'observer', '')
        err = name_error(name)
        if err:
            raise ConfigError(f'parameter observer: {err}')
        active = param(self, 'active', True)
        self.failover = param(self, 'failover', True)
        # fault-injection hook of the fail-over tests: raise in the estimation of this step
        self.fail_at_step = param(self, 'fail_at_step', -1)
        self.retired = False          # stopped on a failure: never takes over again
        self.other_failed = False     # the other observer failed: no one to hand over to
        # standby following the estimates (only where a process death can be failed over:
        # run_graph sets follow_estimates when an observer has a process of its own)
        self.follow = self.failover and param(self, 'follow_estimates', True)
        self.seen_raw = {}            # step -> published estimate payload, the recent steps
        self.seen_floor = 0
        self.observer = name
        self.Ts_ns = scn.run.Ts_ns
        self.stage = ObserverStage(scn, name)
        self.last_est = None
        self.ls = Lockstep(self, scn.run.Ts_ns, scn.run.n_steps, T.OBSERVER, self._compute,
                           frame_id=name, enabled=False)
        qos = C.qos_profile()
        self.handover_pub = self.create_publisher(C.msg_class(C.HANDOVER.type_name),
                                                  C.HANDOVER.name, qos)
        self.handover_enc = C.codec(C.HANDOVER).encoder(name)
        self.handover_dec = C.codec(C.HANDOVER)
        self.pending = None          # the hand-over received, not yet taken
        self.want_active = False
        self.create_subscription(C.msg_class(C.HANDOVER.type_name), C.HANDOVER.name,
                                 self._on_handover, qos, raw=True)
        if self.follow:   # the last published estimate, to take over from if the active dies
            self.est_dec = C.codec(C.ESTIMATE)
            self.resend_pub = self.create_publisher(C.msg_class(C.ESTIMATE_RESEND.type_name),
                                                    C.ESTIMATE_RESEND.name, qos)
            self.create_subscription(C.msg_class(C.ESTIMATE.type_name), C.ESTIMATE.name,
                                     self._on_estimate, qos, raw=True)
        self.trigger_configure()
        if active:
            self.ls.enabled = True
            self.trigger_activate()
        return self.ls

    def _compute(self, k, vals):
        meas, volt, ftc = vals
        try:
            if k == self.fail_at_step:
                raise RuntimeError(f'injected failure at step {k} (parameter fail_at_step)')
            self.last_est = self.stage.step(meas, volt, ftc)
        except Exception as e:
            if not self.failover or self.other_failed:
                raise
            # hand over to the standby (bumpless: our last estimate, this step) and retire
            self.get_logger().error(f'{type(e).__name__}: {e}: failing over to the standby '
                                    f'from step {k}')
            self.retired = True
            self._hand_over(k, failover=True)
            self.trigger_deactivate()        # (lifecycle state follows; nothing more is sent)
            return ()
        return ((C.ESTIMATE.name, self.last_est),)

    def _hand_over(self, k0: int, failover: bool) -> None:
        """Stand by before step k0 and publish the hand-over (last estimate, k0)."""
        self.ls.stand_by()
        est = self.last_est if self.last_est is not None else (0.0,) * len(C.ESTIMATE.fields)
        self.handover_pub.publish(self.handover_enc.encode(
            k0 * self.Ts_ns, _HANDOVER_OF(est + (float(k0), 1.0 if failover else 0.0))))

    def _take_over(self):
        vals, frame = self.pending
        self.pending = None
        k0 = int(vals[_H.next_step])
        if k0 > 0:
            self.stage.reset(_EST_OF_HANDOVER(vals))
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
        if vals[_H.failover] and self.failover:       # the other one failed: take over now
            self.other_failed = True
            if self.retired or self.ls.enabled:
                return
            self.pending = (vals, frame)
            self.get_logger().warn(f'{frame} failed before step '
                                   f'{int(vals[_H.next_step])}: taking over')
            self.trigger_activate()          # on_activate takes the hand-over
            return
        self.pending = (vals, frame)
        if self.want_active and not self.ls.enabled:
            self._take_over()

    def _on_estimate(self, data):
        """Fail-over mode: keep the recent published estimates as they came (the standby's
        take-over point; decoded only at a fail-over, like the kept inputs)."""
        if self.ls.enabled:
            return
        try:
            k = C.stamp_of(data) // self.Ts_ns
        except C.ContractError:
            return          # (the controller refuses and logs it)
        self.seen_raw[k] = bytes(data)
        below = k - RESEND_WINDOW
        if below > self.seen_floor:   # amortised O(1): steps leave the window one by one
            for j in range(self.seen_floor, below):
                self.seen_raw.pop(j, None)
            self.seen_floor = below

    def _seen_estimate(self, j):
        try:
            return C.decode_checked(C.ESTIMATE, self.est_dec, self.seen_raw[j])[1]
        except C.ContractError:
            return None

    def fail_over(self) -> None:
        """The active observer's process died (run_graph: SIGUSR1): take over, bumplessly.

        The step to start at: after the last one the controller answered (its FTC record of
        step j is our input of step j+1) and after the last estimate seen. The state: the last
        estimate seen, advanced silently through any step in between with the buffered inputs.
        """
        if not self.follow or self.ls.enabled or self.retired:
            return
        ls = self.ls
        ftc_idx = next(i for i, inp in enumerate(ls.inputs) if inp.topic is C.FTC)
        k0 = max(ls.last_standby[ftc_idx], max(self.seen_raw, default=-1) + 1, 0)
        ke = max((j for j in self.seen_raw if j < k0 and self._seen_estimate(j) is not None),
                 default=None)
        if ke is not None:
            self.stage.reset(self._seen_estimate(ke))
            for j in range(ke + 1, k0):
                vals = ls.held_inputs(j)
                if vals is None:
                    raise NodeFailure(self.get_name(), RuntimeError(
                        f'fail-over: inputs of step {j} no longer held (window '
                        f'{STANDBY_WINDOW} steps)'))
                meas, volt, ftc = vals
                self.last_est = self.stage.step(meas, volt, ftc)
        self.other_failed = True
        self.get_logger().warn(f'the active observer stopped: taking over at step {k0} from '
                               f'its estimate of step {ke} (fail-over)')
        for j in sorted(self.seen_raw):     # for a recorder that had not got them all
            self.resend_pub.publish(self.seen_raw[j])
        ls.take_over(k0)
        self.want_active = True
        self.trigger_activate()

    def on_activate(self, state):
        self.want_active = True
        if self.pending is not None and not self.ls.enabled:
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
            k0 = self.ls.next_k
            self._hand_over(k0, failover=False)
            self.get_logger().info(f'deactivated before step {k0}')
        return super().on_deactivate(state)



NodeClass = ObserverNode


def setup(node, scn):
    return node.setup(scn)


def main(argv=None):
    sys.exit(run('observer', sys.modules[__name__], argv))
