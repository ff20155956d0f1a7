"""The lockstep engine's step logic, on a stand-in for the rclpy node (no ROS context).

The graph tests run it with real processes; here each rule is checked alone: a step is computed
only from its complete input set and in step order, a standby node keeps a bounded window of
undecoded payloads and validates them only when it takes over, an error names its node.
"""
from __future__ import annotations

import math

import pytest

from imftc_common import contract as C
from imftc_common import topology as T
from imftc_common.lockstep import STANDBY_WINDOW, Lockstep, NodeFailure

TS = 200_000   # ns


class FakeNode:
    def __init__(self, name='observer_lo'):
        self.name = name
        self.callbacks = {}
        self.published = []
        self.errors = []
        node = self

        class Log:
            def error(self, m):
                node.errors.append(m)

            def info(self, m):
                pass
        self.log = Log()

    def get_name(self):
        return self.name

    def get_logger(self):
        return self.log

    def create_subscription(self, _cls, topic, cb, _qos, raw=False):
        self.callbacks[topic] = cb

        class Sub:
            topic_name = topic

            def get_publisher_count(self):
                return 1
        return Sub()

    def create_publisher(self, _cls, topic, _qos):
        node = self

        class Pub:
            def publish(self, data):
                node.published.append((topic, C.stamp_of(data), data))

            def get_subscription_count(self):
                return 9
        return Pub()


def observer(enabled=True, compute=None):
    node = FakeNode()
    seen = []

    def default(k, vals):
        seen.append((k, vals))
        return ((C.ESTIMATE.name, (float(k),) * len(C.ESTIMATE.fields)),)
    ls = Lockstep(node, TS, 1000, T.OBSERVER, compute or default, frame_id='lo',
                  enabled=enabled)
    return node, ls, seen


def send(node, topic, k, values):
    node.callbacks[topic.name](C.codec(topic).encode(k * TS, values))


def inputs_of(node, k, base=1.0):
    send(node, C.CURRENT_MEASURED, k, (base, -base, 0.0))
    send(node, C.VOLTAGE, k - 1, (10 * base, 0.0, 0.0))       # lag 1: stamped k-1
    send(node, C.FTC, k - 1, (base,) * len(C.FTC.fields))


def test_step_computed_once_complete_whatever_the_order_of_arrival():
    node, ls, seen = observer()
    send(node, C.CURRENT_MEASURED, 1, (2.0, 0.0, 0.0))        # step 1 before step 0
    assert seen == []
    send(node, C.CURRENT_MEASURED, 0, (1.0, 0.0, 0.0))        # step 0: lagged inputs initial
    assert [k for k, _ in seen] == [0]
    assert seen[0][1][1] == T.OBSERVER.inputs[1].initial
    send(node, C.VOLTAGE, 0, (5.0, 6.0, 0.0))
    assert [k for k, _ in seen] == [0]                        # step 1 still lacks the FTC
    send(node, C.FTC, 0, (0.5,) * len(C.FTC.fields))
    assert [k for k, _ in seen] == [0, 1]
    assert list(seen[1][1][:2]) == [(2.0, 0.0, 0.0), (5.0, 6.0, 0.0)]
    assert [s for _t, s, _d in node.published] == [0, TS]
    send(node, C.CURRENT_MEASURED, 1, (2.0, 0.0, 0.0))        # late duplicate: refused
    assert ls.refused == 1 and 'duplicate or late' in node.errors[-1]


def test_standby_keeps_a_bounded_window_and_validates_on_take_over():
    node, ls, seen = observer(enabled=False)
    for k in range(500):
        inputs_of(node, k)
    assert seen == [] and node.published == []
    assert all(len(r) <= STANDBY_WINDOW + 1 for r in ls.raw)
    # a bad payload kept while standing by is refused when it would be used, not before
    send(node, C.CURRENT_MEASURED, 500, (math.nan, 0.0, 0.0))
    send(node, C.VOLTAGE, 499, (1.0, 0.0, 0.0))
    send(node, C.FTC, 499, (0.0,) * len(C.FTC.fields))
    assert ls.refused == 0
    ls.take_over(495)
    assert [k for k, _ in seen] == [495, 496, 497, 498, 499]  # from k0, in order, once each
    assert ls.refused == 1 and 'is nan' in node.errors[-1]
    assert ls.next_k == 500                                   # step 500 waits for its current
    send(node, C.CURRENT_MEASURED, 500, (3.0, 0.0, 0.0))
    assert [k for k, _ in seen][-1] == 500 and seen[-1][1][0] == (3.0, 0.0, 0.0)


def test_standby_ends_with_the_run_and_stand_by_returns_the_first_step_not_computed():
    node, ls, seen = observer()
    for k in range(3):
        inputs_of(node, k)
    assert ls.stand_by() == 3
    inputs_of(node, 3)
    assert [k for k, _ in seen] == [0, 1, 2]
    for k in range(4, 1001):
        inputs_of(node, k)
    assert not ls.done
    ls.poll(stall_timeout=5.0)
    assert not ls.done                          # voltage and FTC of step 1000 not yet there
    send(node, C.VOLTAGE, 1000, (0.0, 0.0, 0.0))
    send(node, C.FTC, 1000, (0.0,) * len(C.FTC.fields))
    ls.poll(stall_timeout=5.0)
    assert ls.done


def test_a_failing_compute_is_reported_with_the_node_name():
    def boom(k, vals):
        raise ZeroDivisionError('division by zero in the gain')
    node, ls, _ = observer(compute=boom)
    with pytest.raises(NodeFailure, match=r'^observer_lo: ZeroDivisionError: division by zero'):
        send(node, C.CURRENT_MEASURED, 0, (1.0, 0.0, 0.0))
