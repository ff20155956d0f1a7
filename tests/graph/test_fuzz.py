"""Fuzz every input of every node (issue 10, item 1): real node processes, seeded bad payloads.

Each node runs alone, in the test's own ROS domain, on a 10-step scenario; a peer participant in
the test plays all of its neighbours. The peer feeds the node the simulator's own payloads of its
input topics (the valid inputs) interleaved with bad ones: random bytes, truncated CDR, a wrong
encapsulation header, oversized and empty arrays, swapped field names (or a frame_id where none
belongs), NaN/inf/overflowing values, stamps off the grid, duplicates, late steps, and the valid
inputs themselves out of step order. Checked:

* every bad payload is refused with its reason: the node's log holds exactly the refusal lines
  the contract codec and the lockstep rules predict for the cases sent (compared as multisets,
  since DDS orders messages per topic only), and nothing else is refused;
* the node keeps running and completes the run (exit 0);
* its outputs equal the simulator's, byte for byte, i.e. equal a run with only the valid inputs
  (for the plant: its state; for the recorder: the whole bag is the simulator's file).

The seed is printed (and taken from IMFTC_FUZZ_SEED when set) so that a failure can be replayed.
The number of cases tried is printed per node and in the bad-input table (docs/bad_inputs.md).
"""
from __future__ import annotations

import collections
import os
import re
import time

import numpy as np
import pytest

from conftest import SMOKE, node_exe, wait_until

from imftc_common import contract as C

N = 10                 # the fuzz scenario: 10 steps (smoke.yaml cut to 2 ms)
BATCH = 3              # valid inputs are sent out of order within batches of 3 steps
CASES_PER_STEP = 12    # bad payloads per input topic and step
SEED = int(os.environ.get('IMFTC_FUZZ_SEED', '20261215'))

# node -> (package, executable, inputs as (topic, lag), outputs, extra parameters)
NODES = {
    'plant': ('imftc_plant', 'plant_node', ((C.VOLTAGE, 1), (C.LOAD_TORQUE, 1)),
              (C.CLOCK, C.MOTOR_STATE), ['wait_ready:=[fuzz_peer]']),
    'fault_injector': ('imftc_plant', 'fault_injector_node', ((C.MOTOR_STATE, 0),),
                       (C.CURRENT_MEASURED, C.FAULT_TRUTH), []),
    'ev': ('imftc_ev', 'ev_node', ((C.MOTOR_STATE, 0),),
           (C.LOAD_TORQUE, C.EV_STATE, C.REFERENCE), []),
    'controller': ('imftc_control', 'controller_node',
                   ((C.ESTIMATE, 0), (C.CURRENT_MEASURED, 0), (C.REFERENCE, 0)),
                   (C.VOLTAGE, C.FTC), []),
    'observer_lo': ('imftc_observers', 'observer_node',
                    ((C.CURRENT_MEASURED, 0), (C.VOLTAGE, 1), (C.FTC, 1)), (C.ESTIMATE,),
                    ['observer:=lo', 'active:=true']),
    'recorder': ('imftc_bringup', 'recorder_node', tuple((t, 0) for t in C.ALL_TOPICS), (),
                 []),
}
# categories the recorder refuses: it checks the envelope only (header, size, stamp, step) and
# records values as published (names and values are the consumers' to check)
ENVELOPE = ('random_bytes', 'truncated', 'header', 'oversized', 'empty', 'off_grid', 'late',
            'beyond_end')
CATEGORIES = ENVELOPE + ('swapped_names', 'non_finite')


@pytest.fixture(scope='module')
def fuzz_run(tmp_path_factory):
    """The 10-step scenario and the simulator's payloads of it: {topic: [payload of step k]}."""
    from imftc_bringup.sim import simulate
    from imftc_bringup.scenario import load
    d = tmp_path_factory.mktemp('fuzz')
    scenario = d / 'fuzz10.yaml'
    text = SMOKE.read_text()
    assert 'duration: 1.0' in text
    scenario.write_text(text.replace('duration: 1.0', f'duration: {N * 2e-4!r}'))
    scn = load(str(scenario))
    assert scn.run.n_steps == N
    steps = []
    simulate(scn, 'lo', True, sink=lambda k, payloads: steps.append(payloads))
    payloads = {t.name: [s[i] for s in steps] for i, t in enumerate(C.ALL_TOPICS)}
    return scenario, scn, payloads


class FuzzPeer:
    """One rclpy participant playing every neighbour of the node under test."""

    def __init__(self, domain, inputs, outputs, with_handover=False):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from imftc_common.node_main import ReadyBarrier
        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node('fuzz_peer', context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        qos = C.qos_profile()
        self.pubs = {t.name: self.node.create_publisher(C.msg_class(t.type_name), t.name, qos)
                     for t in inputs + ((C.HANDOVER,) if with_handover else ())}
        self.got = {t.name: [] for t in outputs}
        self.subs = [self.node.create_subscription(
            C.msg_class(t.type_name), t.name,
            lambda d, name=t.name: self.got[name].append(bytes(d)), qos, raw=True)
            for t in outputs]
        self.barrier = ReadyBarrier(self.node, 'fuzz_peer')

    def spin_until(self, predicate, timeout, what):
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError(f'timed out after {timeout:.0f} s waiting for {what}')
            self.ex.spin_once(timeout_sec=0.02)

    def connect(self, node_name, timeout=60.0):
        """Symmetric start-up (see node_main.ReadyBarrier): all our endpoints matched, then
        announce ourselves (the plant waits for us) and wait for the node's announcement."""
        self.spin_until(lambda: all(p.get_subscription_count() >= 1 for p in self.pubs.values())
                        and all(s.get_publisher_count() >= 1 for s in self.subs),
                        timeout, 'the node to match every topic')
        from std_msgs.msg import String
        self.barrier.pub.publish(String(data='fuzz_peer'))
        self.spin_until(lambda: node_name in self.barrier.ready, timeout,
                        f'{node_name} to announce itself ready')

    def close(self):
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.ctx)


class Cases:
    """Seeded generator of bad payloads with the exact refusal line each must produce."""

    def __init__(self, rng, Ts_ns, node, observer_frame='lo'):
        self.rng = rng
        self.Ts_ns = Ts_ns
        self.recorder = node == 'recorder'
        self.frame = observer_frame
        self.expected = collections.Counter()   # log line (after the logger prefix) -> count
        self.tried = collections.Counter()      # category -> count

    def _expect_contract(self, topic, payload, category):
        """Decode as the node does; the ContractError message is what the node must log.

        Fast DDS pads every serialized payload with zeros to a multiple of 4 bytes on the way
        between processes (measured: a 41-byte payload arrives as 44 bytes), so the node sees
        the padded payload; the cases are built so that the padded one is still refused.
        """
        payload = payload + bytes(-len(payload) % 4)
        if topic is C.CLOCK and len(payload) > C.ClockCodec.size:
            # Clock is a bounded type: Fast DDS refuses to send more than its 12 bytes
            # (rmw 'cannot publish data'); such a payload never reaches a node
            self.tried['oversized Clock (refused by the sender)'] += 1
            return ('unsendable', payload)
        if self.recorder:
            cod = C.codec(topic)
            size = cod.size_of(payload) if isinstance(cod, C.JointStateAnyFrame) else cod.size
            if payload[:4] == C.CDR_HEADER and len(payload) == size:
                raise AssertionError(f'{category} case passes the recorder envelope')
            line = f'not recorded: {topic.name}: not a contract payload ({len(payload)} bytes)'
        else:
            try:
                C.decode_checked(topic, C.codec(topic), payload)
            except C.ContractError as e:
                line = f'refused message: {e}'
            else:
                raise AssertionError(f'{category} case on {topic.name} decodes as valid')
        self.expected[line] += 1
        self.tried[category] += 1
        return payload

    def _expect_stamp(self, topic, stamp, k, lag, category):
        self.tried[category] += 1
        if self.recorder:
            if stamp % self.Ts_ns:
                line = f'not recorded: stamp {stamp} ns is not a multiple of Ts = {self.Ts_ns} ns'
            elif k > N:
                line = f"not recorded: {topic.name}: step {k} is after the run's last step {N}"
            else:
                line = None      # 'late' on the recorder: see late_recorder_line
            if line:
                self.expected[line] += 1
            return
        why = 'not on the sample grid' if stamp % self.Ts_ns else 'duplicate or late'
        self.expected[f'refused message on {topic.name}: stamp {stamp} ns ({why})'] += 1

    def encoder(self, topic):
        cod = C.codec(topic)
        return cod.encoder(self.frame) if isinstance(cod, C.JointStateAnyFrame) else cod

    def bad(self, topic, lag, j, valid, first_unused):
        """One bad payload for `topic` around input step j; `valid` is step j's payload."""
        rng = self.rng
        cats = ENVELOPE if self.recorder else CATEGORIES
        cat = cats[int(rng.integers(len(cats)))]
        size = len(valid)
        enc = self.encoder(topic)
        stamp = j * self.Ts_ns
        fields = topic.fields
        if cat == 'random_bytes':
            # not 0 bytes: a zero-length payload stops a Fast DDS writer's stream altogether
            # (measured: nothing it publishes afterwards arrives), which is the sender's loss
            n = int(rng.integers(1, 2 * size))
            if self.recorder and n + (-n % 4) == size:
                n = size + 4
            return self._expect_contract(topic, rng.bytes(n), cat)
        if cat == 'truncated':
            # cut by at least 4 bytes: a cut of 1-3 bytes is padded back to the full size by
            # the transport (see _expect_contract) and is then indistinguishable from a payload
            # whose last value has zero high bytes
            return self._expect_contract(topic, valid[:int(rng.integers(1, size - 3))], cat)
        if cat == 'header':
            heads = (b'\x00\x00\x00\x00', b'\x00\x03\x00\x00', b'\x00\x01\x00\x01',
                     b'\x01\x00\x00\x00', rng.bytes(4))
            head = heads[int(rng.integers(len(heads)))]
            if head == C.CDR_HEADER:
                head = b'\xff' * 4
            return self._expect_contract(topic, head + valid[4:], cat)
        if cat in ('oversized', 'empty'):
            if topic.kind == 'joint_state':
                names = fields + ('extra',) * int(rng.integers(1, 4)) if cat == 'oversized' \
                    else ()
                frame = self.frame if topic is C.ESTIMATE else ''
                data = C.JointStateCodec(names, frame).encode(stamp, [0.5] * len(names))
            elif cat == 'oversized':   # fixed-size types: trailing bytes
                data = valid + bytes(8 * int(rng.integers(1, 4)))
            else:     # the header and stamp only (the header alone for a Clock, all stamp)
                data = valid[:4] if topic is C.CLOCK else valid[:12]
            return self._expect_contract(topic, data, cat)
        if cat == 'swapped_names':
            if topic.kind == 'joint_state' and len(fields) >= 2:
                a, b = rng.choice(len(fields), 2, replace=False)
                names = list(fields)
                names[a], names[b] = names[b], names[a]
                frame = self.frame if topic is C.ESTIMATE else ''
                data = C.JointStateCodec(names, frame).encode(stamp, [0.5] * len(names))
            elif topic.kind == 'clock':
                data = valid + b'\x00' * 4
            else:     # no names in a Vector3Stamped/WrenchStamped: a frame_id where none is
                data = bytearray(valid)
                data[16] = ord('m')
                data = bytes(data)
            return self._expect_contract(topic, data, cat)
        if cat == 'non_finite':
            if topic is C.CLOCK:
                return self.bad(topic, lag, j, valid, first_unused)
            vals = list(C.codec(topic).decode(valid)[1])
            n = 2 if topic.kind == 'vector3' else len(vals)
            choice = int(rng.integers(4))
            if choice == 3 and n >= 2:    # finite values whose sum overflows
                vals[0] = vals[1] = 1.5e308
            elif choice == 2 and n >= 2:  # inf + -inf: the fsum bug of issue 10
                vals[0], vals[1] = float('inf'), -float('inf')
            else:
                vals[int(rng.integers(n))] = (float('nan'), float('inf'), -float('inf'))[
                    choice % 3]
            return self._expect_contract(topic, enc.encode(stamp, vals), cat)
        if cat == 'off_grid':
            s = stamp + int(rng.integers(1, self.Ts_ns))
            self._expect_stamp(topic, s, None, lag, cat)
            return self.encoder(topic).encode(s, C.codec(topic).decode(valid)[1]) \
                if topic is not C.CLOCK else C.ClockCodec().encode(s)
        if cat == 'late':
            # a step the node has consumed already (none before the first: then off the grid)
            if first_unused == 0:
                return self.bad(topic, lag, j, valid, first_unused)
            jj = int(rng.integers(0, first_unused))
            s = jj * self.Ts_ns
            self._expect_stamp(topic, s, jj + lag, lag, cat)
            return ('late', jj)
        if cat == 'beyond_end':
            if not self.recorder:    # lockstep nodes buffer it unused: see test below
                return self.bad(topic, lag, j, valid, first_unused)
            jj = N + 1 + int(rng.integers(0, 1000))
            s = jj * self.Ts_ns
            self._expect_stamp(topic, s, jj, lag, cat)
            return ('step', jj)
        raise AssertionError(cat)


def _refusal_lines(text, node):
    """The node's refusal log lines, without the rcutils prefix '[ERROR] [time] [node]: '."""
    key = 'not recorded: ' if node == 'recorder' else 'refused '
    out = collections.Counter()
    for ln in text.splitlines():
        m = re.search(r'\]: (' + re.escape(key) + r'.*)$', ln)
        if m:
            out[m.group(1)] += 1
    return out


def _node_args(node, scenario, tmp_path):
    pkg, exe, _inputs, _outputs, extra = NODES[node]
    args = [node_exe(pkg, exe), '--ros-args', '-r', f'__node:={node}',
            '-p', f'scenario:={scenario}', '-p', 'stall_timeout:=60.0']
    if node == 'recorder':
        args += ['-p', f'out:={tmp_path / "fuzz.mcap"}']
    else:
        args += ['-p', 'min_subscribers:=1']
    for e in extra:
        args += ['-p', e]
    return args


@pytest.mark.parametrize('node', list(NODES))
def test_fuzz_every_input_is_refused_and_the_outputs_equal_the_valid_run(
        node, procs, ros_env, tmp_path, fuzz_run, bad_inputs):
    scenario, scn, sim = fuzz_run
    _pkg, _exe, inputs, outputs, _extra = NODES[node]
    seed = SEED + list(NODES).index(node)
    print(f'fuzz {node}: seed {seed} (IMFTC_FUZZ_SEED={SEED} replays the run)')
    rng = np.random.default_rng(seed)
    Ts_ns = scn.run.Ts_ns
    p = procs.start(node, _node_args(node, scenario, tmp_path))
    peer = FuzzPeer(int(ros_env['ROS_DOMAIN_ID']), tuple(t for t, _ in inputs), outputs,
                    with_handover=node == 'observer_lo')
    try:
        peer.connect(node)
        if node == 'plant':
            # the source's inputs follow its step 0 in the graph; sent earlier, they would be
            # taken during its start-up barrier and step 0 would run twice (lockstep.py, noted
            # in issue 10's report)
            peer.spin_until(lambda: peer.got[C.MOTOR_STATE.name] or not p.alive(), 60,
                            'the plant to publish step 0')
        cases = Cases(rng, Ts_ns, node)
        rec_late = []                     # recorder: late steps (two possible messages)
        for j0 in range(0, N + 1, BATCH):
            batch = range(j0, min(j0 + BATCH, N + 1))
            sends = []
            for topic, lag in inputs:
                for j in batch:
                    if j + lag > N:
                        continue
                    valid = sim[topic.name][j]
                    for _ in range(CASES_PER_STEP):
                        b = cases.bad(topic, lag, j, valid, j0)
                        if isinstance(b, tuple) and b[0] != 'unsendable':
                            kind, jj = b
                            if kind == 'late':
                                b = sim[topic.name][jj]
                                if node == 'recorder':
                                    rec_late.append((topic.name, jj))
                            else:           # a valid-looking payload after the run's end
                                b = _restamp(topic, valid, jj * Ts_ns)
                        sends.append((topic.name, b))
            # bad payloads first (per topic in order), then the valid inputs of the batch in a
            # random order across topics and steps, then duplicates of some of them
            valid_sends = [(t.name, sim[t.name][j]) for t, lag in inputs for j in batch
                           if j + lag <= N]
            order = rng.permutation(len(valid_sends))
            valid_sends = [valid_sends[i] for i in order]
            # the node ends (and stops reading) once step N is computed: the input that
            # completes step N is held back until every bad payload has been answered
            held = [(name, d) for name, d in valid_sends
                    if C.stamp_of(d) // Ts_ns + dict((t.name, lag) for t, lag in inputs)[name]
                    == N][:1]
            valid_sends = [v for v in valid_sends if v not in held]
            sends += valid_sends
            for i in rng.choice(len(valid_sends), max(1, len(valid_sends) // 2), replace=False):
                name, data = valid_sends[i]
                sends.append((name, data))
                cases.tried['duplicate'] += 1
                if node == 'recorder':
                    rec_late.append((name, C.stamp_of(data) // Ts_ns))
                else:
                    cases.expected[f'refused message on {name}: stamp {C.stamp_of(data)} ns '
                                   f'(duplicate or late)'] += 1
            if node == 'observer_lo':
                for _ in range(CASES_PER_STEP):
                    sends.append((C.HANDOVER.name, _bad_handover(rng, cases, Ts_ns)))
            for name, data in sends:
                if isinstance(data, tuple):          # ('unsendable', payload)
                    with pytest.raises(Exception, match='cannot publish data'):
                        peer.pubs[name].publish(data[1])
                    continue
                peer.pubs[name].publish(data)
            n_expected = sum(cases.expected.values()) + len(rec_late)
            try:
                wait_until(lambda: sum(_refusal_lines(p.text(), node).values()) >= n_expected
                           or not p.alive(), 60, f'{n_expected} refusals logged by {node}')
            except AssertionError as e:
                raise AssertionError(f'{e}: {_diff(_refusal_lines(p.text(), node), cases.expected)}'
                                     ) from None
            assert p.alive(), p.text()
            for name, data in held:
                peer.pubs[name].publish(data)
            # the node's steps of this batch: step k needs every input j = k - lag
            want = min(min(max(batch) + lag for _, lag in inputs), N) + 1
            for t in outputs:
                peer.spin_until(lambda t=t: len(peer.got[t.name]) >= want or not p.alive(), 60,
                                f'{node} output {t.name} step {want - 1}')
                assert p.alive(), p.text()
        assert p.wait(timeout=60) == 0, p.text()          # completed the run
    finally:
        peer.close()
    got = _refusal_lines(p.text(), node)
    for name, k in rec_late:          # recorder: written already, or still being assembled
        a = f'not recorded: {name}: step {k} arrived after it was written (duplicate?)'
        b = f'not recorded: {name}: second message for step {k}'
        hit = a if got[a] > 0 else b
        assert got[hit] > 0, (name, k)
        got[hit] -= 1
    got = +got
    assert got == cases.expected, _diff(got, cases.expected)
    # the outputs are those of a run with the valid inputs only: the simulator's, bytewise
    if node == 'recorder':
        assert (tmp_path / 'fuzz.mcap').read_bytes() == _sim_bag(tmp_path, scn, sim)
    for t in outputs:
        assert peer.got[t.name] == sim[t.name], f'{node}: {t.name} differs from the simulator'
    total = sum(cases.tried.values())
    print(f'fuzz {node}: {total} bad payloads tried: {dict(cases.tried)}')
    for cat, n in sorted(cases.tried.items()):
        bad_inputs.add('message', f'{node} inputs ({", ".join(t.name for t, _ in inputs)}): '
                       f'{cat.replace("_", " ")}, {n} cases (seed {seed})',
                       'refused, one log line with the reason; node runs on and completes; '
                       'outputs equal the valid-only run byte for byte')


def _restamp(topic, valid, stamp):
    data = bytearray(valid)
    sec, nsec = divmod(stamp, C.NS_PER_S)
    data[4:12] = C._STAMP.pack(sec, nsec)
    return bytes(data)


def _bad_handover(rng, cases, Ts_ns):
    """A bad /observer/handover payload (the observer's control input): refused and logged."""
    enc = C.codec(C.HANDOVER).encoder('ekf')
    vals = [0.1] * len(C.HANDOVER.fields)
    good = enc.encode(3 * Ts_ns, vals)
    kind = int(rng.integers(4))
    if kind == 0:
        data = rng.bytes(int(rng.integers(1, 2 * len(good))))
    elif kind == 1:
        data = good[:int(rng.integers(1, len(good)))]
    elif kind == 2:
        vals[int(rng.integers(len(vals)))] = float('nan')
        data = enc.encode(3 * Ts_ns, vals)
    else:
        data = C.JointStateCodec(C.HANDOVER.fields, 'smo').encode(3 * Ts_ns, vals)
    try:
        C.decode_checked(C.HANDOVER, C.codec(C.HANDOVER), data + bytes(-len(data) % 4))
    except C.ContractError as e:
        cases.expected[f'refused hand-over: {e}'] += 1
        cases.tried['handover'] += 1
        return data
    raise AssertionError('bad hand-over decodes as valid')


def _sim_bag(tmp_path, scn, sim):
    """The simulator's bag of the fuzz scenario (same writer, same steps)."""
    from imftc_common.bag import BagWriter
    from imftc_common.steps import StepWriter
    path = tmp_path / 'sim.mcap'
    with BagWriter(path, overwrite=True) as w:
        sw = StepWriter(w, scn.run.Ts_ns, scenario=scn)
        for k in range(N + 1):
            sw.add_step(k, [sim[t.name][k] for t in C.ALL_TOPICS])
    return path.read_bytes()


def _diff(got, want):
    extra = got - want
    missing = want - got
    return f'logged but not expected: {dict(extra)}; expected but not logged: {dict(missing)}'
