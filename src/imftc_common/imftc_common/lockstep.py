"""Lockstep runtime of the graph's nodes: the thin, shared shell around each stage.

A node's role (``topology.Role``) declares its inputs (topic + lag) and outputs; ``Lockstep``
subscribes raw (serialized) to the inputs, validates every payload with the contract codec,
buffers it by step, and calls the node's ``compute(k, inputs)`` as soon as every input of step k
is there; the returned values are encoded and published stamped ``k * Ts``. The lag says which
step an input belongs to: the voltage stamped k-1 is an input of the plant's step k (lag 1); for
k < lag the input is all zeros.

Determinism: a step is computed only from its complete input set, in step order, whatever the
order of arrival; every topic has exactly one message per step (duplicates, late messages and
messages from a second publisher are refused and logged). Reliable keep-all QoS means nothing is
dropped; a start-up barrier (every output matched with its expected subscribers before the first
publish) means nothing is published into the void.

Standby: a disabled Lockstep (the standby observer) follows its inputs without computing, keeps
the payloads of the most recent ``STANDBY_WINDOW`` steps undecoded, and can ``take_over`` at any
step inside that window (validating what it kept then).

Failure: ``Stall`` is raised when no step completes within ``stall_timeout`` (a peer died or never
came): the message names the missing inputs. Any exception raised while handling a message is
re-raised as ``NodeFailure`` carrying the node's name, so that a process holding several nodes
(composition) names the one that failed.
"""
from __future__ import annotations

import time

from imftc_common import contract as C
from imftc_common import topology as T
from imftc_common.topology import Input  # noqa: F401  (the nodes' import point)


# Steps of inputs a standby (disabled) node keeps: a take-over starts at most one step after the
# newest input it has seen.
STANDBY_WINDOW = 64


class Stall(RuntimeError):
    """No step completed within the stall timeout."""


class Intrusion(RuntimeError):
    """A second publisher appeared on an input that must have exactly one."""


class NodeFailure(RuntimeError):
    """An error inside one node of a process: names the node."""

    def __init__(self, node: str, cause: BaseException):
        super().__init__(f'{node}: {type(cause).__name__}: {cause}')
        self.node = node
        self.cause = cause


class Lockstep:
    """Step engine bound to an rclpy node (composition: works for Node and LifecycleNode)."""

    def __init__(self, node, Ts_ns: int, n_steps: int, role: T.Role, compute, *,
                 frame_id: str = '', enabled: bool = True):
        self.node = node
        self.name = node.get_name()
        self.log = node.get_logger()
        self.Ts_ns = Ts_ns
        self.n_steps = n_steps
        self.role = role
        self.inputs = list(role.inputs)
        self.compute = compute
        self.next_k = 0
        self.done = False
        self.enabled = enabled
        self.last_progress = time.monotonic()
        self.buffers = [dict() for _ in self.inputs]
        self.refused = 0
        self.failure = None   # a NodeFailure caught where it cannot propagate (lifecycle)
        self.t_first = self.t_done = None   # wall time of the first and of the last step
        self.first_computed = 0
        self.decoders = [C.codec(i.topic) for i in self.inputs]
        qos = C.qos_profile()
        self.subs = []
        for idx, inp in enumerate(self.inputs):
            self.subs.append(node.create_subscription(
                C.msg_class(inp.topic.type_name), inp.topic.name, self._make_callback(idx), qos,
                raw=True))
        self.outputs = list(role.outputs)
        self.encoders = {}
        self.pubs = {}
        for t in self.outputs:
            self.pubs[t.name] = node.create_publisher(C.msg_class(t.type_name), t.name, qos)
            dec = C.codec(t)
            self.encoders[t.name] = dec.encoder(frame_id) if hasattr(dec, 'encoder') else dec
        self.last_standby = [-1] * len(self.inputs)
        self.raw = [dict() for _ in self.inputs]   # standby: step -> payload, recent steps
        self.raw_floor = 0
        self.expected = T.expected_subscribers(role)

    # -- configuration (before the barrier) --------------------------------------------------
    def expect_subscribers(self, n: int) -> None:
        """A node run outside the full graph (replay, tests): n subscribers per output."""
        self.expected = {name: n for name in self.expected}

    def use_null_compute(self) -> None:
        """Benchmark baseline: same topics, types and hops, trivial computation."""
        zeros = [(t.name, (0.0,) * (0 if t is C.CLOCK else len(t.fields))) for t in self.outputs]
        self.compute = lambda k, vals: zeros

    # -- barrier -------------------------------------------------------------------------------
    def unmatched(self):
        """What keeps this node from being ready: unmatched inputs (reader side) and, when it
        publishes, outputs short of their expected subscribers (writer side)."""
        missing = [f'{i.topic.name} (no publisher)' for i, s in zip(self.inputs, self.subs)
                   if s.get_publisher_count() < 1]
        if self.enabled:
            missing += [f'{n} ({p.get_subscription_count()}/{self.expected[n]} subscribers)'
                        for n, p in self.pubs.items()
                        if p.get_subscription_count() < self.expected[n]]
        return missing

    def start(self) -> None:
        """The run's source: compute and publish step 0 (its inputs are all initial)."""
        self.last_progress = time.monotonic()
        if self.role.source:
            self._guarded(self.run_step, 0, [i.initial for i in self.inputs])

    # -- standby and take-over -------------------------------------------------------------------
    def stand_by(self) -> int:
        """Stop computing before the next step; return that step (the first not computed)."""
        self.enabled = False
        return self.next_k

    def take_over(self, k0: int) -> None:
        """Compute from step k0 on, with the inputs kept while standing by (validated now: a
        refused one is logged and the step waits for nothing else, as in the active path)."""
        self._prune(k0)
        for idx, raw in enumerate(self.raw):
            buf = self.buffers[idx]
            for k in sorted(raw):
                if k >= k0 and k not in buf:
                    v = self._decode_kept(idx, raw[k])
                    if v is not None:
                        buf[k] = v
            raw.clear()
        self.next_k = k0
        self.enabled = True
        self.last_progress = time.monotonic()
        self._guarded(self._advance)

    def held_inputs(self, k: int):
        """The inputs of step k this node holds (standby: decoded and validated now), or None
        when one of them is missing or refused."""
        vals = []
        for idx, inp in enumerate(self.inputs):
            if k < inp.lag:
                vals.append(inp.initial)
                continue
            v = self.buffers[idx].get(k)
            if v is None and k in self.raw[idx]:
                v = self._decode_kept(idx, self.raw[idx][k])
            if v is None:
                return None
            vals.append(v)
        return vals

    def _decode_kept(self, idx: int, data):
        """A payload kept while standing by, validated as on the active path (None: refused,
        and logged)."""
        try:
            out = C.decode_checked(self.inputs[idx].topic, self.decoders[idx], data)
        except C.ContractError as e:
            self.refused += 1
            self.log.error(f'refused message: {e}')
            return None
        return out[1] if len(out) == 2 else (out[1], out[2])

    # -- input path ----------------------------------------------------------------------------
    def _guarded(self, fn, *args):
        try:
            return fn(*args)
        except NodeFailure:
            raise
        except Exception as e:
            raise NodeFailure(self.name, e) from e

    def _make_callback(self, idx):
        inp = self.inputs[idx]
        dec = self.decoders[idx]
        buf = self.buffers[idx]
        topic = inp.topic
        Ts_ns = self.Ts_ns
        lag = inp.lag
        single = inp.single_publisher
        sub_of = self.subs
        name = self.name

        def callback(data):
            # Zero-cost in CPython 3.11 unless raised: attributes any failure to this node.
            try:
                # A message cannot be attributed to its publisher in these rclpy wheels (no
                # publisher_gid in the message info), so a second publisher on a single-source
                # input is refused as a whole: nothing more from that topic is used and the node
                # stops (a drive that does not know who commands it must not keep running).
                if single and sub_of[idx].get_publisher_count() > 1:   # matched writers, ~1 us
                    self.refused += 1
                    names = ', '.join(sorted(f'{i.node_namespace.rstrip("/")}/{i.node_name}'
                                             for i in self.node.get_publishers_info_by_topic(
                                                 topic.name)))
                    raise Intrusion(f'second publisher on {topic.name} ({names}): input refused')
                if not self.enabled:
                    self._keep_raw(idx, data)
                    return
                try:
                    out = C.decode_checked(topic, dec, data)
                except C.ContractError as e:
                    self.refused += 1
                    self.log.error(f'refused message: {e}')
                    return
                stamp = out[0]
                j, rem = divmod(stamp, Ts_ns)
                k = j + lag
                if rem or k < self.next_k or k in buf:
                    self.refused += 1
                    why = 'not on the sample grid' if rem else 'duplicate or late'
                    self.log.error(f'refused message on {topic.name}: stamp {stamp} ns ({why})')
                    return
                buf[k] = out[1] if len(out) == 2 else (out[1], out[2])
                self._advance()
            except NodeFailure:
                raise
            except Exception as e:
                raise NodeFailure(name, e) from e
        return callback

    def _keep_raw(self, idx: int, data) -> None:
        """Standby: keep the payload of the recent steps as it came; it is validated only if
        this node takes over (measured: decoding and pruning every message made the standby
        observer cost ~30 % of the composed graph's throughput)."""
        try:
            stamp = C.stamp_of(data)
        except C.ContractError:   # shorter than a header: nothing to keep
            self.refused += 1
            self.log.error(f'refused message on {self.inputs[idx].topic.name}: not a contract '
                           f'payload ({len(data)} bytes)')
            return
        j, rem = divmod(stamp, self.Ts_ns)
        if rem:
            return
        k = j + self.inputs[idx].lag
        if k > self.last_standby[idx]:
            self.last_standby[idx] = k
        self.raw[idx][k] = data
        below = k - STANDBY_WINDOW
        if below > self.raw_floor:   # amortised O(1): steps leave the window one by one
            for r in self.raw:
                for old in range(self.raw_floor, below):
                    r.pop(old, None)
            self.raw_floor = below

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
        """Compute and publish step k."""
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

    # -- supervision (called between spins) ------------------------------------------------------
    def missing_inputs(self):
        k = self.next_k
        return [f'{i.topic.name} (step {k - i.lag})' for i, b in zip(self.inputs, self.buffers)
                if k >= i.lag and k not in b]

    def poll(self, stall_timeout: float) -> None:
        """End a standby node with the run (every input delivered the last step); raise Stall
        when an enabled node has not completed a step within `stall_timeout`."""
        if self.failure is not None:
            raise self.failure
        if self.done:
            return
        if not self.enabled:
            if min(k - i.lag for k, i in zip(self.last_standby, self.inputs)) >= self.n_steps:
                self.done = True
            return
        if time.monotonic() - self.last_progress > stall_timeout:
            raise NodeFailure(self.name, Stall(
                f'no progress for {stall_timeout:.1f} s at step {self.next_k}: waiting for '
                + ', '.join(self.missing_inputs())))

    def finish(self) -> str:
        """Reliable delivery of the last step before the DDS writers go away; a summary line."""
        from rclpy.duration import Duration
        for p in self.pubs.values():
            p.wait_for_all_acked(Duration(seconds=5.0))
        if self.t_first is None:
            return f'run complete (standby throughout), {self.refused} refused'
        done = self.t_done if self.t_done is not None else time.monotonic()
        n = self.next_k - self.first_computed
        dt = max(done - self.t_first, 1e-9)
        return (f'run complete: {n} steps in {done - self.t_first:.2f} s ({n / dt:.0f} steps/s), '
                f'{self.refused} refused')

    def close(self) -> None:
        """Nothing to finalise (the recorder's participant finalises its bag here)."""
