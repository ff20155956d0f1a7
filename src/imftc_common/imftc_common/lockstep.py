"""Lockstep runtime of the graph's nodes: the thin, shared shell around each stage.

A node declares its inputs (topic + lag) and outputs; ``Lockstep`` subscribes raw (serialized)
to the inputs, validates every payload with the contract codec, buffers it by step, and calls the
node's ``compute(k, inputs)`` as soon as every input of step k is there; the returned values are
encoded and published stamped ``k * Ts``. The lag says which step an input belongs to: the
voltage stamped k-1 is an input of the plant's step k (lag 1); for k < lag the input's
``initial`` value is used.

Determinism: a step is computed only from its complete input set, in step order, whatever the
order of arrival; every topic has exactly one message per step (duplicates, late messages and
messages from a second publisher are refused and logged). Reliable keep-all QoS means nothing is
dropped; a start-up barrier (every output matched with its expected subscribers before the first
publish) means nothing is published into the void.

Failure: ``Stall`` is raised when no step completes within ``stall_timeout`` (a peer died or never
came): the message names the missing inputs. Nodes exit non-zero with a one-line error.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

from imftc_common import contract as C

# Who subscribes to what in a full run (recorder and both observers included: the standby
# observer follows the inputs so that it can take over). The start-up barrier waits until each
# publisher has matched this many subscribers; a node started outside
# the full graph (replay, tests) overrides the numbers with the min_subscribers parameter.
SUBSCRIBERS = {
    C.CLOCK.name: ('recorder',),
    C.MOTOR_STATE.name: ('fault_injector', 'ev', 'recorder'),
    C.CURRENT_MEASURED.name: ('observer_lo', 'observer_ekf', 'controller', 'recorder'),
    C.FAULT_TRUTH.name: ('recorder',),
    C.ESTIMATE.name: ('controller', 'recorder'),
    C.VOLTAGE.name: ('plant', 'observer_lo', 'observer_ekf', 'recorder'),
    C.FTC.name: ('observer_lo', 'observer_ekf', 'recorder'),
    C.REFERENCE.name: ('controller', 'recorder'),
    C.LOAD_TORQUE.name: ('plant', 'recorder'),
    C.EV_STATE.name: ('recorder',),
}


class Stall(RuntimeError):
    """No step completed within the stall timeout."""


class Intrusion(RuntimeError):
    """A second publisher appeared on an input that must have exactly one."""


@dataclass
class Input:
    topic: C.Topic
    lag: int = 0
    initial: tuple = None          # values used for steps k < lag
    single_publisher: bool = True  # lock onto the first publisher; refuse any other


class Lockstep:
    """Step engine bound to an rclpy node (composition: works for Node and LifecycleNode)."""

    def __init__(self, node, Ts_ns: int, n_steps: int, inputs, outputs, compute, *,
                 expected_subscribers=None, frame_id: str = '', first_step: int = 0):
        self.node = node
        self.log = node.get_logger()
        self.Ts_ns = Ts_ns
        self.n_steps = n_steps
        self.inputs = list(inputs)
        self.compute = compute
        self.next_k = first_step
        self.done = False
        self.enabled = True
        self.last_progress = time.monotonic()
        self.buffers = [dict() for _ in self.inputs]
        self.refused = 0
        self.t_first = self.t_done = None   # wall time of the first and of the last step
        self.first_computed = 0
        self.decoders = [C.codec(i.topic) for i in self.inputs]
        qos = C.qos_profile()
        self.subs = []
        for idx, inp in enumerate(self.inputs):
            cb = self._make_callback(idx)
            self.subs.append(node.create_subscription(
                C.msg_class(inp.topic.type_name), inp.topic.name, cb, qos, raw=True))
        self.outputs = list(outputs)
        self.encoders = {}
        self.pubs = {}
        for t in self.outputs:
            self.pubs[t.name] = node.create_publisher(C.msg_class(t.type_name), t.name, qos)
            dec = C.codec(t)
            self.encoders[t.name] = dec.encoder(frame_id) if hasattr(dec, 'encoder') else dec
        self.standby_window = None    # steps of inputs a disabled (standby) node keeps
        self.last_standby = [-1] * len(self.inputs)
        exp = expected_subscribers or {}
        self.expected = {t.name: exp.get(t.name, len(SUBSCRIBERS[t.name])) for t in self.outputs}

    # -- barrier -------------------------------------------------------------------------------
    def unmatched(self):
        """Outputs that have not yet matched their expected subscribers."""
        return [f'{n} ({p.get_subscription_count()}/{self.expected[n]} subscribers)'
                for n, p in self.pubs.items() if p.get_subscription_count() < self.expected[n]]

    def unmatched_inputs(self):
        """Inputs whose subscription has not yet matched a publisher (reader side)."""
        return [f'{i.topic.name} (no publisher)' for i, s in zip(self.inputs, self.subs)
                if s.get_publisher_count() < 1]

    # -- input path ----------------------------------------------------------------------------
    def _make_callback(self, idx):
        inp = self.inputs[idx]
        dec = self.decoders[idx]
        buf = self.buffers[idx]
        topic = inp.topic
        Ts_ns = self.Ts_ns
        lag = inp.lag

        single = inp.single_publisher
        sub_of = self.subs

        def callback(data):
            # A message cannot be attributed to its publisher in these rclpy wheels (no
            # publisher_gid in the message info), so a second publisher on a single-source input
            # is refused as a whole: nothing more from that topic is used and the node stops
            # (a drive that does not know who commands it must not keep running).
            if single and sub_of[idx].get_publisher_count() > 1:   # matched writers, ~1 us
                self.refused += 1
                names = ', '.join(sorted(f'{i.node_namespace.rstrip("/")}/{i.node_name}'
                                         for i in self.node.get_publishers_info_by_topic(
                                             topic.name)))
                raise Intrusion(f'second publisher on {topic.name} ({names}): input refused')
            try:
                out = C.decode_checked(topic, dec, data)
            except C.ContractError as e:
                self.refused += 1
                self.log.error(f'refused message: {e}')
                return
            stamp = out[0]
            j, rem = divmod(stamp, Ts_ns)
            k = j + lag
            if not self.enabled:
                if rem:
                    return
                self.last_standby[idx] = k
                if self.standby_window is not None:   # standby: keep only the recent steps
                    self._prune(k - self.standby_window)
                if k < self.next_k:
                    return
            if rem or k < self.next_k or k in buf:
                self.refused += 1
                why = 'not on the sample grid' if rem else 'duplicate or late'
                self.log.error(f'refused message on {topic.name}: stamp {stamp} ns ({why})')
                return
            buf[k] = out[1] if len(out) == 2 else (out[1], out[2])
            self._advance()
        return callback

    def _prune(self, below: int) -> None:
        if below > self.next_k:
            self.next_k = below
            for buf in self.buffers:
                for j in [j for j in buf if j < below]:
                    del buf[j]

    def _advance(self) -> None:
        while self.enabled and not self.done:
            k = self.next_k
            vals = []
            for inp, buf in zip(self.inputs, self.buffers):
                if k < inp.lag:
                    vals.append(inp.initial)
                    continue
                v = buf.get(k)
                if v is None:
                    return
                vals.append(v)
            for inp, buf in zip(self.inputs, self.buffers):
                buf.pop(k, None)
            self.run_step(k, vals)

    def run_step(self, k: int, vals) -> None:
        """Compute and publish step k (also called directly by a source node at k = 0)."""
        if self.t_first is None:
            self.t_first = time.monotonic()
            self.first_computed = k
        outputs = self.compute(k, vals)
        stamp = k * self.Ts_ns
        for name, values in outputs:
            self.pubs[name].publish(self.encoders[name].encode(stamp, values))
        self.next_k = k + 1
        self.last_progress = time.monotonic()
        if k >= self.n_steps:
            self.done = True
            self.t_done = self.last_progress

    def missing_inputs(self):
        k = self.next_k
        return [f'{i.topic.name} (step {k - i.lag})' for i, b in zip(self.inputs, self.buffers)
                if k >= i.lag and k not in b]

    def check_stall(self, timeout: float) -> None:
        if not self.done and self.enabled and time.monotonic() - self.last_progress > timeout:
            raise Stall(f'no progress for {timeout:.1f} s at step {self.next_k}: waiting for '
                        + ', '.join(self.missing_inputs()))
