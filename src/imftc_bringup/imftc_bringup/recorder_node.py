"""Recorder node: raw (serialized) subscriptions to every contract topic, written to MCAP.

It is a lockstep participant in the sense that matters: every publisher waits at start-up until
the recorder has matched (lockstep.SUBSCRIBERS), and the keep-all reliable QoS makes a publisher
wait rather than drop when the recorder falls behind, so no step can be lost. Messages are
written through StepWriter (complete steps, canonical topic order: reproducible files). The run
ends when every topic has delivered steps 0..N; SIGINT/SIGTERM or a stall flush what was
received (nothing is dropped) and finalise the file (summary, indexes) before exiting.
"""
from __future__ import annotations

import sys
import time

from imftc_common import contract as C
from imftc_common.node_main import (READY_TOPIC, ConfigError, ReadyBarrier, close_node,
                                    make_executor, param)


def main(argv=None) -> int:  # noqa: C901 (one linear start-up sequence)
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from imftc_common.bag import BagError, BagWriter
    from imftc_common.scenario import ScenarioError, load
    from imftc_common.steps import StepWriter
    argv = sys.argv if argv is None else argv
    try:
        rclpy.init(args=argv)
    except Exception as e:
        print(f'recorder: cannot start: {str(e).splitlines()[0]}', file=sys.stderr)
        return 2
    node = rclpy.create_node('recorder')
    writer = sw = None
    code = 0
    try:
        scn = load(param(node, 'scenario', ''))
        out = param(node, 'out', '')
        if not out:
            raise ConfigError('parameter out: required (path of the MCAP file to write)')
        stall = param(node, 'stall_timeout', 5.0)
        startup = param(node, 'startup_timeout', 60.0)
        N = scn.run.n_steps
        names = param(node, 'topics', [''])
        names = [n for n in names if n]
        unknown = [n for n in names if n not in C.BY_NAME]
        if unknown:
            raise ConfigError(f'parameter topics: unknown topic(s) {", ".join(unknown)}')
        topics = [C.BY_NAME[n] for n in names] if names else list(C.ALL_TOPICS)
        writer = BagWriter(out, overwrite=True)
        sw = StepWriter(writer, scn.run.Ts_ns, topics, scenario=scn)
        log = node.get_logger()
        last = {'t': time.monotonic()}

        def make_cb(topic):
            name = topic.name
            size = C.codec(topic).size   # the estimate too: every frame_id has one size

            def cb(data):
                # The recorder keeps what was published (consumers validate values); it only
                # checks the envelope it relies on: CDR header, size and the step stamp.
                try:
                    data = bytes(data)
                    if data[:4] != C.CDR_HEADER or (size is not None and len(data) != size):
                        raise C.ContractError(f'{name}: not a contract payload '
                                              f'({len(data)} bytes)')
                    sw.add(name, C.stamp_of(data), data)
                except (ValueError, C.ContractError) as e:
                    log.error(f'not recorded: {e}')
                    return
                last['t'] = time.monotonic()
            return cb

        qos = C.qos_profile()
        for t in topics:
            node.create_subscription(C.msg_class(t.type_name), t.name, make_cb(t), qos, raw=True)
        ex = make_executor()
        ex.add_node(node)
        subs = list(node.subscriptions)
        ReadyBarrier(node, node.get_name()).wait(
            ex, lambda: [s.topic_name for s in subs if s.get_publisher_count() < 1
                         and s.topic_name != READY_TOPIC], (), startup)
        while sw.next_k <= N:
            ex.spin_once(timeout_sec=0.2)
            idle = time.monotonic() - last['t']
            if idle > (stall if sw.next_k > 0 else startup):
                raise RuntimeError(f'no message for {idle:.1f} s; recorded {sw.next_k} complete '
                                   f'steps of {N + 1}')
        log.info(f'recorded {sw.next_k} steps x {len(topics)} topics -> {out}')
    except (ScenarioError, ConfigError, BagError) as e:
        print(f'recorder: {e}', file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    except Exception as e:
        print(f'recorder: {type(e).__name__}: {e}', file=sys.stderr)
        code = 1
    finally:
        if sw is not None:
            partial = sw.flush_all()
            if partial:
                print(f'recorder: bag finalised with {sw.next_k} complete steps and {partial} '
                      'incomplete step(s) after them', file=sys.stderr)
        if writer is not None:
            writer.close()
        close_node(node)
    return code


if __name__ == '__main__':
    sys.exit(main())
