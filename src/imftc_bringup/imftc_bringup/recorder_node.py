"""Recorder node: raw (serialized) subscriptions to every contract topic, written to MCAP.

It is a lockstep participant in the sense that matters: every publisher waits at start-up until
the recorder has matched (topology: the recorder subscribes to every topic), and the keep-all
reliable QoS makes a publisher wait rather than drop when the recorder falls behind, so no step
can be lost. Messages are written through StepWriter (complete steps, canonical topic order:
reproducible files). The run ends when every topic has delivered steps 0..N; SIGINT/SIGTERM, a
stall or the failure of a node composed with it flush what was received (nothing is dropped)
and finalise the file (summary, indexes) before the process exits.

Live view (``foxglove_port`` >= 0, ``run_graph.sh --foxglove``): the recorder already receives
every message of the run, so it also serves them to Foxglove clients (``foxglove_bridge``
core: the same bytes, decimated by step) instead of a viewer process adding a second delivery
of every message (measured: docs/performance.md). Per message this costs one modulo of the
stamp; a kept step is handed to the server's own threads, which never wait for a client.
"""
from __future__ import annotations

import sys
import time

from imftc_bringup.scenario import load_scenario  # noqa: F401  (node_main's loader)
from imftc_common import contract as C
from imftc_common import topology as T
from imftc_common.lockstep import NodeFailure
from imftc_common.node_main import ConfigError, param, run


class Recorder:
    """The recorder's participant in the node runtime (same protocol as ``Lockstep``)."""

    role = T.RECORDER

    def __init__(self, node, scn):
        from imftc_common.bag import BagError, BagWriter
        from imftc_common.steps import StepWriter
        self.name = node.get_name()
        self.log = node.get_logger()
        out = param(node, 'out', '')
        if not out:
            raise ConfigError('parameter out: required (path of the MCAP file to write)')
        names = [n for n in param(node, 'topics', ['']) if n]
        unknown = [n for n in names if n not in C.BY_NAME]
        if unknown:
            raise ConfigError(f'parameter topics: unknown topic(s) {", ".join(unknown)}')
        self.topics = [C.BY_NAME[n] for n in names] if names else list(C.ALL_TOPICS)
        self.out = out
        self.N = scn.run.n_steps
        self.live = self._live_server(node, scn)    # before the bag: a busy port creates none
        try:
            self.writer = BagWriter(out, overwrite=True)
        except BagError as e:
            raise ConfigError(str(e)) from None
        self.sw = StepWriter(self.writer, scn.run.Ts_ns, self.topics, scenario=scn)
        self.last = time.monotonic()
        qos = C.qos_profile()
        self.subs = [node.create_subscription(C.msg_class(t.type_name), t.name,
                                              self._make_cb(t), qos, raw=True)
                     for t in self.topics]
        if C.ESTIMATE in self.topics:   # a fail-over's re-sent estimates (not in the barrier)
            self.resend_sub = node.create_subscription(
                C.msg_class(C.ESTIMATE_RESEND.type_name), C.ESTIMATE_RESEND.name,
                self._on_resend, qos, raw=True)

    def _on_resend(self, data):
        """Estimates of a dead observer, re-sent by its successor: write those still missing
        (same bytes as published), ignore those already here."""
        data = bytes(data)
        try:
            C.decode_checked(C.ESTIMATE, C.codec(C.ESTIMATE), data)
            k = C.stamp_of(data) // self.sw.Ts_ns
            slot = self.sw.pending.get(k)
            i = self.sw.order[C.ESTIMATE.name]
            if k < self.sw.next_k or (slot is not None and slot[i] is not None):
                return
            self.sw.add(C.ESTIMATE.name, C.stamp_of(data), data)
        except (ValueError, C.ContractError) as e:
            self.log.error(f'not recorded (re-sent estimate): {e}')
            return
        except Exception as e:
            raise NodeFailure(self.name, e) from e
        self.last = time.monotonic()

    def _live_server(self, node, scn):
        from imftc_bringup import foxglove_bridge as F
        port = param(node, 'foxglove_port', -1)
        host = param(node, 'foxglove_host', F.DEFAULT_HOST)
        rate = param(node, 'foxglove_rate_hz', F.DEFAULT_RATE_HZ)
        if port == -1:
            return None
        try:
            live = F.serve_run(scn, self.topics, host=host, port=port, rate_hz=rate)
        except F.BridgeConfigError as e:
            raise ConfigError(f'parameter foxglove_{e}') from None
        print(F.serving_line(f'{self.name}: foxglove', live, host, len(self.topics),
                             scn.run.Ts), flush=True)
        return live

    def _make_cb(self, topic):
        name = topic.name
        codec = C.codec(topic)
        size = codec.size
        # the estimate: the size of the frame_id it names (the observers' names pad differently)
        size_of = codec.size_of if isinstance(codec, C.JointStateAnyFrame) else None
        sw = self.sw
        live = self.live

        def cb(data):
            # The recorder keeps what was published (consumers validate values); it only checks
            # the envelope it relies on: CDR header, size and the step stamp.
            try:
                data = bytes(data)
                if data[:4] != C.CDR_HEADER or len(data) != (size_of(data) if size_of else size):
                    raise C.ContractError(f'{name}: not a contract payload ({len(data)} bytes)')
                stamp = C.stamp_of(data)
                sw.add(name, stamp, data)
                if live is not None:
                    live.forward(name, stamp, data)
            except (ValueError, C.ContractError) as e:
                self.log.error(f'not recorded: {e}')
                return
            except Exception as e:   # the bag cannot be written (disk full, ...): stop, named
                raise NodeFailure(self.name, e) from e
            self.last = time.monotonic()
        return cb

    @property
    def next_k(self) -> int:
        return self.sw.next_k

    @property
    def done(self) -> bool:
        return self.sw.next_k > self.N

    def unmatched(self):
        return [f'{s.topic_name} (no publisher)' for s in self.subs
                if s.get_publisher_count() < 1]

    def start(self) -> None:
        self.last = time.monotonic()

    def poll(self, stall_timeout: float) -> None:
        idle = time.monotonic() - self.last
        if not self.done and idle > stall_timeout:
            raise NodeFailure(self.name, RuntimeError(
                f'no message for {idle:.1f} s; recorded {self.sw.next_k} complete steps of '
                f'{self.N + 1}'))

    def finish(self) -> str:
        return f'recorded {self.sw.next_k} steps x {len(self.topics)} topics -> {self.out}'

    def close(self) -> None:
        """Flush every step received and finalise the file (summary, indexes)."""
        partial = self.sw.flush_all()
        if partial:
            print(f'{self.name}: bag finalised with {self.sw.next_k} complete steps and '
                  f'{partial} incomplete step(s) after them', file=sys.stderr)
        self.writer.close()
        if self.live is not None:
            self.live.stop()


def setup(node, scn):
    return Recorder(node, scn)


def main(argv=None) -> int:
    return run('recorder', sys.modules[__name__], argv)


if __name__ == '__main__':
    sys.exit(main())
