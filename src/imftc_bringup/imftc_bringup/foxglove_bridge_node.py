"""Foxglove bridge node: the contract topics of a running graph (or a replay), live in Foxglove.

    foxglove_bridge --ros-args -p scenario:=FILE [-p port:=8765] [-p host:=127.0.0.1]
                    [-p rate_hz:=50.0] [-p wait_ready:=[...]] [-p topics:=[...]]

The core (channels, decimation, server) is ``imftc_bringup.foxglove_bridge``; this is its ROS
adapter. It must never hold the lockstep back, which decides how it is built:

* QoS: best-effort, keep-last ``queue_depth`` subscriptions. A reliable writer does not wait for
  a best-effort reader (no acknowledgements, nothing kept for it in the writer's keep-all
  history); the graph's own reliable keep-all QoS (``contract.qos_profile``) would make every
  publisher wait for this process whenever it falls behind.
* Not in the start-up barrier: the barrier counts matched subscribers per publisher
  (``topology.expected_subscribers``); a bridge reader matched early could stand in for a graph reader
  that has not matched yet. So the bridge creates no subscription before every node of
  ``wait_ready`` (default: all nodes of the graph) has announced itself on /imftc/ready, i.e.
  before every publisher's count was reached without it. It then announces itself (a replay
  with ``--wait-ready foxglove_bridge`` and ``lazy:=false`` waits for it; the graph does not).
* Lazy readers (``lazy``, default true): a topic gets its DDS reader only while some client is
  subscribed to its channel (and loses it when the last one leaves): with nobody watching the
  bridge costs the graph nothing. A new reader is matched within a few hundred ms, so a
  viewer misses the samples published meanwhile.
* No per-message callback: the node is not spun after start-up. Every ``poll_period`` s it takes
  the queued payloads, forwards the kept steps and drops the others. A sample is forwarded at
  most ~``poll_period`` after it was published; above ``queue_depth / poll_period`` steps/s
  older samples would be overwritten in DDS before they are seen (1000 / 0.02 s = 50,000
  steps/s, far above the graph's ~700).
* Nice 10: on a machine the drive saturates, the viewer takes the CPU the lockstep leaves.

Exit codes: 0 stopped by SIGINT/SIGTERM, 1 runtime failure (the graph never came), 2 bad
configuration (port in use or invalid, scenario, rate, unknown topic): one line on stderr.
"""
from __future__ import annotations

import os
import sys
import time

NICE = 10


def graph_nodes():
    """The nodes of a full run (topology.GRAPH): the default wait_ready."""
    from imftc_common.topology import GRAPH
    return [i.name for i in GRAPH]


def bridge_qos(depth: int):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


def main(argv=None) -> int:  # noqa: C901 (one linear start-up sequence)
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from imftc_common import contract as C
    from imftc_common.bag import BagError
    from imftc_common.node_main import ConfigError, ReadyBarrier, close_node, param
    from imftc_bringup.scenario import ScenarioError, load
    from imftc_bringup import foxglove_bridge as F
    argv = sys.argv if argv is None else argv
    # Before any thread exists (DDS, WebSocket server): they inherit it. On a machine the drive
    # saturates, the viewer takes what CPU the lockstep leaves; a starved best-effort reader
    # loses samples, it never makes a writer wait.
    os.nice(NICE)
    try:
        rclpy.init(args=argv)
    except Exception as e:
        print(f'foxglove_bridge: cannot start: {str(e).splitlines()[0]}', file=sys.stderr)
        return 2
    node = rclpy.create_node('foxglove_bridge')
    server = None
    code = 0
    try:
        path = param(node, 'scenario', '')
        if not path:
            raise ConfigError('parameter scenario: required (path to a scenario YAML)')
        host = param(node, 'host', F.DEFAULT_HOST)
        port = param(node, 'port', F.DEFAULT_PORT)
        rate = param(node, 'rate_hz', F.DEFAULT_RATE_HZ)
        names = [n for n in param(node, 'topics', ['']) if n]
        wait_ready = [n for n in param(node, 'wait_ready', graph_nodes()) if n]
        startup = param(node, 'startup_timeout', 60.0)
        depth = param(node, 'queue_depth', 1000)
        poll = param(node, 'poll_period', 0.02)
        lazy = param(node, 'lazy', True)
        if depth < 1 or not poll > 0 or not startup > 0:
            raise ConfigError('parameter queue_depth/poll_period/startup_timeout: must be > 0')
        try:
            F.check_port(port)
            scn = load(path)
            F.decimation(scn.run.Ts, rate)
        except F.BridgeConfigError as e:
            raise ConfigError(f'parameter {e}') from None
        unknown = [n for n in names if n not in C.BY_NAME]
        if unknown:
            raise ConfigError(f'parameter topics: unknown topic(s) {", ".join(unknown)}')
        topics = [C.BY_NAME[n] for n in names] if names else list(C.ALL_TOPICS)
        server = F.serve_run(scn, topics, host=host, port=port, rate_hz=rate)
        print(F.serving_line('foxglove_bridge', server, host, len(topics), scn.run.Ts),
              flush=True)
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        barrier = ReadyBarrier(node, node.get_name())
        deadline = time.monotonic() + startup
        while not set(wait_ready) <= barrier.ready:      # bounded: startup_timeout
            if time.monotonic() > deadline:
                absent = ', '.join(sorted(set(wait_ready) - barrier.ready))
                raise RuntimeError(f'after {startup:.0f} s: node(s) not ready: {absent}')
            ex.spin_once(timeout_sec=0.05)
        qos = bridge_qos(depth)

        def subscribe(t):
            # No callback ever runs: the node is not spun once its subscriptions exist.
            return node.create_subscription(C.msg_class(t.type_name), t.name, lambda _: None,
                                            qos, raw=True)
        subs = {t.name: (subscribe(t) if not lazy else None) for t in topics}
        barrier.wait(ex, lambda: [f'{n} (no publisher)' for n, s in subs.items()
                                  if s is not None and s.get_publisher_count() < 1], (), startup)
        ex.remove_node(node)
        stamp_of = C.stamp_of
        while rclpy.ok():
            for t in topics:
                name = t.name
                sub = subs[name]
                if lazy:   # a DDS reader only while some client watches the channel
                    wanted = server.subscribed(name)
                    if wanted and sub is None:
                        sub = subs[name] = subscribe(t)
                    elif not wanted and sub is not None:
                        node.destroy_subscription(sub)
                        sub = subs[name] = None
                if sub is None:
                    continue
                with sub.handle:
                    take = sub.handle.take_message
                    msg_type = sub.msg_type
                    while True:
                        got = take(msg_type, True)
                        if got is None:
                            break
                        server.forward(name, stamp_of(got[0]), got[0])
            time.sleep(poll)    # the polling period (pacing, not synchronisation)
    except (ScenarioError, ConfigError, BagError, F.BridgeConfigError) as e:
        print(f'foxglove_bridge: {e}', file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    except Exception as e:
        print(f'foxglove_bridge: {type(e).__name__}: {e}', file=sys.stderr)
        code = 1
    finally:
        if server is not None:
            sent = ', '.join(f'{t} {n}' for t, n in server.forwarded.items() if n)
            print(f'foxglove_bridge: stopped; forwarded {sent or "nothing"}', flush=True)
            server.stop()
        close_node(node)
    return code


if __name__ == '__main__':
    sys.exit(main())
