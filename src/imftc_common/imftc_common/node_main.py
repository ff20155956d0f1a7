"""The common ``main`` of every lockstep node: init, parameters, scenario, barrier, spin, exit.

Exit codes: 0 run complete (or stopped by SIGINT/SIGTERM), 1 runtime failure (stall, peer lost),
2 bad configuration (parameter, scenario). Every failure is one line on stderr naming the node
and the problem, e.g. ``plant: scenario.Ts: must be > 0, got -1.0``.
"""
from __future__ import annotations

import sys
import time

from imftc_common.lockstep import NodeFailure
from imftc_common.scenario import ScenarioError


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
        self.announced = False
        self._msg = String
        self.pub = node.create_publisher(String, READY_TOPIC, qos)
        self.sub = node.create_subscription(String, READY_TOPIC,
                                            lambda m: self.ready.add(m.data), qos)

    def poll(self, missing, wait_for) -> bool:
        """One non-blocking step: announce once `missing` (what this node still lacks) is
        empty; True once it has announced and every node of `wait_for` has announced."""
        if not missing and not self.announced:
            self.pub.publish(self._msg(data=self.name))
            self.announced = True
        return self.announced and set(wait_for) <= self.ready

    def wait(self, executor, unmatched, wait_for, timeout: float) -> None:
        """Spin until `unmatched()` is empty, announce, then until `wait_for` have announced."""
        deadline = time.monotonic() + timeout
        while not self.poll(unmatched(), wait_for):
            if time.monotonic() > deadline:
                what = unmatched() + [f'node {n} not ready'
                                      for n in sorted(set(wait_for) - self.ready)]
                raise RuntimeError(f'start-up barrier: after {timeout:.0f} s: ' + ', '.join(what))
            executor.spin_once(timeout_sec=0.05)


def close_node(node, shutdown: bool = True) -> None:
    """Destroy `node` and shut rclpy down: the `finally` of every entry point (idempotent)."""
    import rclpy
    if node is not None:
        try:
            node.destroy_node()
        except Exception:   # already destroyed by a signal-driven shutdown
            pass
    if shutdown and rclpy.ok():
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


class _Member:
    """One node of the process: its rclpy node, its participant (Lockstep or recorder) and its
    run parameters."""

    def __init__(self, node, module, scn_cache):
        self.node = node
        self.name = node.get_name()
        path = param(node, 'scenario', '')
        if not path:
            raise ConfigError('parameter scenario: required (path to a scenario YAML)')
        self.stall_timeout = param(node, 'stall_timeout', 5.0)
        self.startup_timeout = param(node, 'startup_timeout', 60.0)
        if self.stall_timeout <= 0 or self.startup_timeout <= 0:
            raise ConfigError('parameter stall_timeout/startup_timeout: must be > 0')
        null = param(node, 'null_compute', False)
        min_subs = param(node, 'min_subscribers', -1)
        self.wait_ready = [n for n in param(node, 'wait_ready', ['']) if n]
        # the module's own sections (its package's schema.load_scenario); composed nodes of
        # one package share one parse of the same file
        key = (path, module.load_scenario)
        if key not in scn_cache:
            scn_cache[key] = module.load_scenario(path)
        self.part = module.setup(node, scn_cache[key])
        if min_subs >= 0:
            self.part.expect_subscribers(min_subs)
        if null:
            self.part.use_null_compute()
        self.barrier = ReadyBarrier(node, self.name)
        self.source = self.part.role.source
        self.deadline = None
        self.ready = False

    def try_ready(self) -> bool:
        """One non-blocking step of the start-up barrier; start the run when complete."""
        if self.deadline is None:
            self.deadline = time.monotonic() + self.startup_timeout
        missing = self.part.unmatched()
        if self.barrier.poll(missing, self.wait_ready if self.source else ()):
            self.part.start()
            self.ready = True
        elif time.monotonic() > self.deadline:
            absent = sorted(set(self.wait_ready) - self.barrier.ready) if self.source else []
            what = missing + [f'node {n} not ready' for n in absent]
            raise NodeFailure(self.name, RuntimeError(
                f'start-up barrier: after {self.startup_timeout:.0f} s: ' + ', '.join(what)))
        return self.ready


def run(node_name: str, module, argv=None) -> int:
    """Run one lockstep node in this process (its own executable): see `run_nodes`."""
    return run_nodes([(node_name, module)], argv)


def run_nodes(instances, argv=None) -> int:  # noqa: C901 (one linear life cycle)
    """Run several nodes in this process on one executor (ROS 2 manual composition).

    instances: (node name, module) pairs; the module has ``setup(node, scn)`` returning the
    node's participant (a ``Lockstep``, or the recorder's), and optionally ``NodeClass`` (the
    rclpy node class, e.g. a LifecycleNode subclass). Every node stays a separate rclpy node with
    its own name, parameters (node-specific overrides: ``-p <node>:<param>:=<value>``), topics,
    ready barrier, stall detection and services; nothing in a node depends on whether it runs
    alone or composed. The first failure of any node ends the process, naming that node; the
    others are closed (the recorder finalises its bag).
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    argv = sys.argv if argv is None else argv
    label = '+'.join(n for n, _m in instances)
    # SIGUSR1 from run_graph: the active observer's process died; the standby observer (if in
    # this process) takes over (observer_node.ObserverNode.fail_over). Installed first: the
    # default action of SIGUSR1 would end the process.
    import signal
    failover = []
    signal.signal(signal.SIGUSR1, lambda _sig, _frame: failover.append(True))
    try:
        rclpy.init(args=argv)
    except Exception as e:  # malformed --params-file and the like
        print(f'{label}: cannot start: {str(e).splitlines()[0]}', file=sys.stderr)
        return 2
    members = []
    nodes = []
    current = label
    code = 0
    error = ''
    try:
        scn_cache = {}
        for name, module in instances:
            current = name
            cls = getattr(module, 'NodeClass', None)
            node = cls(name) if cls is not None else rclpy.create_node(name)
            nodes.append(node)
            current = node.get_name()
            members.append(_Member(node, module, scn_cache))
        current = label
        ex = make_executor()
        for node in nodes:
            ex.add_node(node)
        pending = list(members)
        while pending:
            pending = [m for m in pending if not m.try_ready()]
            if pending:
                ex.spin_once(timeout_sec=0.05)
        # The C++ executor dispatches every event of the next 50 ms without returning to
        # Python (measured: ~2,000 against ~1,600 steps/s with a spin_once per event); a future
        # that never completes makes the call a bounded "spin for 50 ms".
        from rclpy.task import Future
        never = Future()
        while True:
            ex.spin_until_future_complete(never, timeout_sec=0.05)
            if failover:
                failover.clear()
                for m in members:
                    hook = getattr(m.node, 'fail_over', None)
                    if hook is not None:
                        hook()
            for m in members:
                m.part.poll(m.stall_timeout if m.part.next_k > 0 else m.startup_timeout)
            if all(m.part.done for m in members):
                break
        for m in members:
            m.node.get_logger().info(m.part.finish())
    except (ScenarioError, ConfigError) as e:
        error, code = f'{current}: {e}', 2
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    except NodeFailure as e:   # stall, lost peer, intrusion, core failure: one line, non-zero
        error, code = str(e), 1
    except Exception as e:
        error, code = f'{current}: {type(e).__name__}: {e}', 1
    finally:
        for m in members:
            try:
                m.part.close()
            except Exception as e:   # one close failing must not keep the others open
                print(f'{m.name}: close: {type(e).__name__}: {e}', file=sys.stderr)
                code = code or 1
        for node in nodes:
            close_node(node, shutdown=False)
        close_node(None)
    if error:   # last, after what the closes printed: the line a supervisor reports
        print(error, file=sys.stderr)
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
