"""The common ``main`` of every lockstep node: init, parameters, scenario, barrier, spin, exit.

Exit codes: 0 run complete (or stopped by SIGINT/SIGTERM), 1 runtime failure (stall, peer lost),
2 bad configuration (parameter, scenario). Every failure is one line on stderr naming the node
and the problem, e.g. ``plant: scenario.Ts: must be > 0, got -1.0``.
"""
from __future__ import annotations

import sys
import time

from imftc_common import contract as C
from imftc_common.scenario import ScenarioError, load


class ConfigError(ValueError):
    """A bad node parameter: the message names it."""


def param(node, name: str, default):
    """Declare and read a parameter, with a one-line error naming it on a wrong type."""
    from rclpy.exceptions import InvalidParameterTypeException, ParameterException
    try:
        value = node.declare_parameter(name, default).value
    except (InvalidParameterTypeException, ParameterException, TypeError) as e:
        raise ConfigError(f'parameter {name}: {str(e).splitlines()[0]}') from None
    if type(value) is not type(default):
        raise ConfigError(f'parameter {name}: expected {type(default).__name__}, '
                          f'got {value!r}')
    return value


READY_TOPIC = '/imftc/ready'


class ReadyBarrier:
    """Start-up barrier of the run, symmetric in DDS terms.

    A publisher seeing a subscriber matched does not mean that subscriber has matched the
    publisher yet (discovery is asymmetric): a message sent in between is lost for it (measured:
    the first ~60 steps of a re-observation went missing). So every node announces itself on a
    latched /imftc/ready topic once its subscriptions have matched their publishers (reader side)
    and its outputs their expected subscribers (writer side); the run's source (the plant, or the
    replayer) sends step 0 only when every node it waits for has announced. Nothing downstream
    publishes before step 0 reaches it, so nothing is ever published into an unmatched reader.
    """

    def __init__(self, node, name: str):
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import String
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=64,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.name = name
        self.ready = set()
        self._msg = String
        self.pub = node.create_publisher(String, READY_TOPIC, qos)
        self.sub = node.create_subscription(String, READY_TOPIC,
                                            lambda m: self.ready.add(m.data), qos)

    def wait(self, executor, unmatched, wait_for, timeout: float) -> None:
        """Spin until `unmatched()` is empty, announce, then until `wait_for` have announced."""
        deadline = time.monotonic() + timeout
        announced = False
        while True:
            missing = unmatched()
            if not missing and not announced:
                self.pub.publish(self._msg(data=self.name))
                announced = True
            absent = sorted(set(wait_for) - self.ready)
            if announced and not absent:
                return
            if time.monotonic() > deadline:
                what = missing + [f'node {n} not ready' for n in absent]
                raise RuntimeError(f'start-up barrier: after {timeout:.0f} s: ' + ', '.join(what))
            executor.spin_once(timeout_sec=0.05)


def close_node(node) -> None:
    """Destroy `node` and shut rclpy down: the `finally` of every entry point (idempotent)."""
    import rclpy
    if node is not None:
        try:
            node.destroy_node()
        except Exception:   # already destroyed by a signal-driven shutdown
            pass
    if rclpy.ok():
        rclpy.try_shutdown()


def make_executor():
    """The executor of every node: rclpy's C++ EventsExecutor (IMFTC_EXECUTOR=single: the
    classic SingleThreadedExecutor). Measured on this 2-core machine: see docs/performance.md."""
    import os
    if os.environ.get('IMFTC_EXECUTOR', 'events') == 'single':
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor()
    from rclpy.experimental.events_executor import EventsExecutor
    return EventsExecutor()


def run(node_name: str, setup, argv=None, node_class=None) -> int:
    """Run one lockstep node. `setup(node, scn) -> (lockstep, is_source, on_idle)`.

    node_class: a Node subclass to instantiate with the node name (default: a plain Node).
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    argv = sys.argv if argv is None else argv
    try:
        rclpy.init(args=argv)
    except Exception as e:  # malformed --params-file and the like
        print(f'{node_name}: cannot start: {str(e).splitlines()[0]}', file=sys.stderr)
        return 2
    node = None
    code = 0
    try:
        node = node_class(node_name) if node_class is not None else rclpy.create_node(node_name)
        path = param(node, 'scenario', '')
        if not path:
            raise ConfigError('parameter scenario: required (path to a scenario YAML)')
        stall_timeout = param(node, 'stall_timeout', 5.0)
        startup_timeout = param(node, 'startup_timeout', 60.0)
        if stall_timeout <= 0 or startup_timeout <= 0:
            raise ConfigError('parameter stall_timeout/startup_timeout: must be > 0')
        null = param(node, 'null_compute', False)
        min_subs = param(node, 'min_subscribers', -1)
        scn = load(path)
        ls, is_source, on_idle = setup(node, scn)
        if min_subs >= 0:   # node run outside the full graph (replay, tests)
            ls.expected = {n: min_subs for n in ls.expected}
        if null:   # benchmark baseline: same topics, types and hops, trivial computation
            zeros = [(t.name, (0.0,) * (0 if t is C.CLOCK else len(t.fields)))
                     for t in ls.outputs]
            ls.compute = lambda k, vals: zeros
        ex = make_executor()
        ex.add_node(node)
        wait_ready = [n for n in param(node, 'wait_ready', ['']) if n]
        barrier = ReadyBarrier(node, node.get_name())
        barrier.wait(ex, lambda: ls.unmatched_inputs() + (ls.unmatched() if ls.enabled else []),
                     wait_ready if is_source else (), startup_timeout)
        ls.last_progress = time.monotonic()
        if is_source:
            ls.run_step(0, [i.initial for i in ls.inputs])
        while not ls.done:
            ex.spin_once(timeout_sec=0.1)
            if on_idle is not None:
                on_idle()
            ls.check_stall(stall_timeout if ls.next_k > 0 else startup_timeout)
        # reliable delivery of the last step before the DDS writers go away
        from rclpy.duration import Duration
        for p in ls.pubs.values():
            p.wait_for_all_acked(Duration(seconds=5.0))
        if ls.t_first is None:
            node.get_logger().info(f'run complete (standby throughout), {ls.refused} refused')
        else:
            done = ls.t_done if ls.t_done is not None else time.monotonic()
            n = ls.next_k - ls.first_computed
            node.get_logger().info(f'run complete: {n} steps in {done - ls.t_first:.2f} s '
                                   f'({n / max(done - ls.t_first, 1e-9):.0f} steps/s), '
                                   f'{ls.refused} refused')
    except (ScenarioError, ConfigError) as e:
        print(f'{node_name}: {e}', file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    except Exception as e:  # Stall, lost peer, core failure: one line, non-zero
        print(f'{node_name}: {type(e).__name__}: {e}', file=sys.stderr)
        code = 1
    finally:
        close_node(node)
    return code


def progress_printer(node, Ts: float, n_steps: int, every: float = 2.0):
    """on_idle hook of the plant: log simulation time and steps/s every `every` seconds."""
    state = {'t': time.monotonic(), 'k': 0, 't0': time.monotonic()}

    def tick(k: int):
        now = time.monotonic()
        if now - state['t'] >= every:
            rate = (k - state['k']) / (now - state['t'])
            node.get_logger().info(f'progress: t = {k * Ts:.3f} / {n_steps * Ts:.3f} s, '
                                   f'{rate:.0f} steps/s')
            state['t'], state['k'] = now, k
    return tick
