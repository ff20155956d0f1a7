"""Topic contract (imftc_common.contract) and step-ordered writing (imftc_common.steps).

Not physics: CDR is a lossless byte encoding, so every comparison is exact (bytes / floats
compared with ==). The reference serializer is rosbags' (strict XCDR1, zero padding); decoding
is also checked with rclpy's C deserializer. Random values come from a seeded generator.
"""
import os
import sys

import pytest

if not os.environ.get('AMENT_PREFIX_PATH') and os.path.isdir(
        os.path.join(sys.prefix, 'share', 'ament_index')):
    os.environ['AMENT_PREFIX_PATH'] = sys.prefix  # the venv is the ament prefix here

np = pytest.importorskip('numpy')
pytest.importorskip('rosbags')
rclpy_ser = pytest.importorskip('rclpy.serialization')

from rosbags.typesys import Stores, get_typestore  # noqa: E402

from imftc_common import contract as C  # noqa: E402
from imftc_common.steps import StepWriter  # noqa: E402

TS = get_typestore(Stores.ROS2_JAZZY)
TOPICS = C.ALL_TOPICS + (C.HANDOVER,)
N_RANDOM = 25


def _frames(topic):
    return C.OBSERVER_NAMES if topic in (C.ESTIMATE, C.HANDOVER) else ('',)


def _encoder(topic, frame):
    cod = C.codec(topic)
    return cod.encoder(frame) if isinstance(cod, C.JointStateAnyFrame) else cod


def _random_values(rng, topic):
    n = len(topic.fields)
    # mix of magnitudes, signs, exact zeros and extremes of the double range
    v = rng.normal(0, 1, n) * 10.0 ** rng.integers(-300, 300, n)
    v[rng.random(n) < 0.1] = 0.0
    return tuple(float(x) for x in v)


def _random_stamp(rng):
    return int(rng.integers(0, 2 ** 31 - 1)) * C.NS_PER_S + int(rng.integers(0, C.NS_PER_S))


def _rosbags_cdr(topic, frame, stamp_ns, values):
    """The same message built and serialized by rosbags."""
    T = TS.types
    sec, nsec = divmod(stamp_ns, C.NS_PER_S)
    time = T['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec)
    header = T['std_msgs/msg/Header'](stamp=time, frame_id=frame)
    Vector3 = T['geometry_msgs/msg/Vector3']
    if topic.kind == 'joint_state':
        msg = T['sensor_msgs/msg/JointState'](
            header=header, name=list(topic.fields), position=np.array(values, dtype=np.float64),
            velocity=np.array([], dtype=np.float64), effort=np.array([], dtype=np.float64))
    elif topic.kind == 'vector3':
        msg = T['geometry_msgs/msg/Vector3Stamped'](header=header, vector=Vector3(*values))
    elif topic.kind == 'wrench_torque_z':
        wrench = T['geometry_msgs/msg/Wrench'](force=Vector3(0.0, 0.0, 0.0),
                                               torque=Vector3(0.0, 0.0, values[0]))
        msg = T['geometry_msgs/msg/WrenchStamped'](header=header, wrench=wrench)
    elif topic.kind == 'clock':
        msg = T['rosgraph_msgs/msg/Clock'](clock=time)
    else:
        raise AssertionError(topic.kind)
    return bytes(TS.serialize_cdr(msg, topic.type_name))


def _cases():
    for t in TOPICS:
        for f in _frames(t):
            yield pytest.param(t, f, id=f'{t.name}{"[" + f + "]" if f else ""}')


@pytest.mark.parametrize('topic, frame', list(_cases()))
def test_encoder_matches_rosbags_and_rclpy(topic, frame):
    rng = np.random.default_rng([TOPICS.index(topic), len(frame)])   # fixed per case
    enc = _encoder(topic, frame)
    dec = C.codec(topic)
    cls = C.msg_class(topic.type_name)
    for i in range(N_RANDOM):
        stamp = 0 if i == 0 else _random_stamp(rng)
        values = _random_values(rng, topic)
        if topic.kind == 'clock':
            values = ()
        data = enc.encode(stamp, values)
        assert isinstance(data, bytes) and len(data) == enc.size
        assert data == _rosbags_cdr(topic, frame, stamp, values)
        # rosbags reads it back
        back = TS.deserialize_cdr(data, topic.type_name)
        # rclpy (C deserializer) reads it back
        msg = rclpy_ser.deserialize_message(data, cls)
        sec, nsec = divmod(stamp, C.NS_PER_S)
        if topic.kind == 'clock':
            assert (msg.clock.sec, msg.clock.nanosec) == (sec, nsec)
            assert (back.clock.sec, back.clock.nanosec) == (sec, nsec)
        else:
            assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (sec, nsec)
            assert msg.header.frame_id == frame
        if topic.kind == 'joint_state':
            assert list(msg.name) == list(topic.fields)
            assert tuple(msg.position) == values
            assert len(msg.velocity) == 0 and len(msg.effort) == 0
            assert tuple(back.position) == values
        elif topic.kind == 'vector3':
            assert (msg.vector.x, msg.vector.y, msg.vector.z) == values
        elif topic.kind == 'wrench_torque_z':
            w = msg.wrench
            assert (w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y) == (0.0,) * 5
            assert w.torque.z == values[0]
        # our decoder round trip (exact)
        out = dec.decode(data)
        assert out[0] == stamp
        if topic.kind == 'clock':
            assert out[1] == (stamp / C.NS_PER_S,)
        else:
            assert tuple(out[1]) == values
        if isinstance(dec, C.JointStateAnyFrame):
            assert out[2] == frame


def _payload(topic, values=None, frame=None):
    frame = _frames(topic)[0] if frame is None else frame
    if values is None:
        values = tuple(0.5 + i for i in range(len(topic.fields)))
    return _encoder(topic, frame).encode(1_234_000_000, values)


@pytest.mark.parametrize('topic', TOPICS, ids=[t.name for t in TOPICS])
def test_wrong_size_refused(topic):
    dec = C.codec(topic)
    data = _payload(topic)
    C.decode_checked(topic, dec, data)
    for bad in (data[:-1], data + b'\x00', data + b'\x00' * 8, data[:8], b''):
        with pytest.raises(C.ContractError, match=f'^{topic.name}: '):
            C.decode_checked(topic, dec, bad)


def _joint_state_topics():
    return [t for t in TOPICS if t.kind == 'joint_state']


@pytest.mark.parametrize('topic', _joint_state_topics(), ids=lambda t: t.name)
def test_wrong_names_refused(topic):
    dec = C.codec(topic)
    frame = _frames(topic)[0]
    # same sizes, one name changed (first character swapped): only the names differ
    for j in range(len(topic.fields)):
        names = list(topic.fields)
        names[j] = ('X' if names[j][0] != 'X' else 'Y') + names[j][1:]
        data = C.JointStateCodec(names, frame).encode(0, [1.0] * len(names))
        assert len(data) == len(_payload(topic))
        with pytest.raises(C.ContractError, match=f'^{topic.name}: '):
            C.decode_checked(topic, dec, data)
    # names in another order
    names = list(reversed(topic.fields))
    with pytest.raises(C.ContractError):
        C.decode_checked(topic, dec, C.JointStateCodec(names, frame).encode(0, [1.0] * len(names)))
    # wrong frame_id of the same length
    if topic in (C.ESTIMATE, C.HANDOVER):
        data = C.JointStateCodec(topic.fields, 'smo').encode(0, [1.0] * len(topic.fields))
        with pytest.raises(C.ContractError, match="unknown frame_id 'smo'"):
            C.decode_checked(topic, dec, data)
    else:
        data = C.JointStateCodec(topic.fields, 'map').encode(0, [1.0] * len(topic.fields))
        with pytest.raises(C.ContractError):
            C.decode_checked(topic, dec, data)


def test_vector_and_wrench_layout_refused():
    for topic in (C.CURRENT_MEASURED, C.VOLTAGE, C.LOAD_TORQUE):
        data = bytearray(_payload(topic))
        data[16] = ord('x')               # frame_id must be empty: '' -> 'x' (same size)
        with pytest.raises(C.ContractError, match=f'^{topic.name}: '):
            C.decode_checked(topic, C.codec(topic), bytes(data))
        data = bytearray(_payload(topic))
        data[0:4] = b'\x00\x00\x00\x00'   # big-endian / wrong encapsulation header
        with pytest.raises(C.ContractError):
            C.decode_checked(topic, C.codec(topic), bytes(data))
    # WrenchStamped: only torque.z may be set
    w = TS.types['geometry_msgs/msg/Wrench']
    V = TS.types['geometry_msgs/msg/Vector3']
    H = TS.types['std_msgs/msg/Header'](stamp=TS.types['builtin_interfaces/msg/Time'](0, 0),
                                        frame_id='')
    msg = TS.types['geometry_msgs/msg/WrenchStamped'](
        header=H, wrench=w(force=V(1.0, 0.0, 0.0), torque=V(0.0, 0.0, 2.0)))
    data = bytes(TS.serialize_cdr(msg, C.LOAD_TORQUE.type_name))
    with pytest.raises(C.ContractError, match='only torque.z'):
        C.decode_checked(C.LOAD_TORQUE, C.codec(C.LOAD_TORQUE), data)


@pytest.mark.parametrize('topic', [t for t in TOPICS if t.kind != 'clock'],
                         ids=lambda t: t.name)
@pytest.mark.parametrize('bad', [float('nan'), float('inf'), -float('inf')])
def test_non_finite_refused(topic, bad):
    dec = C.codec(topic)
    n = len(topic.fields) if topic.kind != 'vector3' else 2
    for j in range(n):
        values = [1.0] * len(topic.fields)
        values[j] = bad
        data = _payload(topic, tuple(values))
        with pytest.raises(C.ContractError, match=f'^{topic.name}: field {topic.fields[j]} '):
            C.decode_checked(topic, dec, data)


@pytest.mark.parametrize('topic', [C.VOLTAGE, C.ESTIMATE, C.FTC, C.EV_STATE],
                         ids=lambda t: t.name)
@pytest.mark.parametrize('bad, why', [
    ((float('inf'), -float('inf')), 'field .* is inf'),      # math.fsum: ValueError
    ((-float('inf'), float('inf')), 'field .* is -inf'),
    ((float('nan'), float('inf')), 'field .* is nan'),
    ((1e308, 1e308), 'values overflow'),                      # math.fsum: OverflowError
    ((-1e308, -1e308), 'values overflow'),
    ((1.7e308, 1.7e308), 'values overflow'),
])
def test_non_finite_sums_refused_as_contract_errors(topic, bad, why):
    # A payload whose fsum raises (instead of returning inf/nan) must still be a ContractError:
    # the lockstep refuses and logs ContractErrors, any other exception kills the node.
    values = (*bad, *[1.0] * (len(topic.fields) - 2))
    with pytest.raises(C.ContractError, match=f'^{topic.name}: {why}'):
        C.decode_checked(topic, C.codec(topic), _payload(topic, values))


def test_stamp_of_short_payload_is_a_contract_error():
    assert C.stamp_of(_payload(C.ESTIMATE, None, 'lo')) == 1_234_000_000
    for bad in (b'', C.CDR_HEADER, C.CDR_HEADER + b'\x01' * 7):
        with pytest.raises(C.ContractError, match='too short for a stamp'):
            C.stamp_of(bad)


def test_large_finite_values_that_do_not_overflow_are_accepted():
    # the refusal is about overflow, not size: 1e308 and -1e308 in one message sum to 0
    values = (1e308, -1e308, 0.0)
    assert C.decode_checked(C.VOLTAGE, C.codec(C.VOLTAGE), _payload(C.VOLTAGE, values))[1] \
        == values


def test_topic_table_is_consistent():
    names = [t.name for t in C.ALL_TOPICS]
    assert len(set(names)) == len(names)
    assert set(C.BY_NAME) == set(names)
    for t in TOPICS:
        assert C.msg_class(t.type_name).__name__ == t.type_name.split('/')[-1]
        assert len(set(t.fields)) == len(t.fields)
    assert set(C.HANDOVER.fields) == set(C.ESTIMATE.fields) | {'next_step', 'failover'}


# ---------------------------------------------------------------------------------------------
# StepWriter
# ---------------------------------------------------------------------------------------------
class FakeWriter:
    def __init__(self):
        self.records = []
        self.topics = []
        self.meta = []

    def add_metadata(self, name, data):
        self.meta.append((name, data))

    def add_topic(self, name, type_name):
        self.topics.append((name, type_name))

    def write(self, topic, stamp, payload):
        self.records.append((topic, stamp, payload))


TS_NS = 200_000


def _step_messages(n_steps, topics=C.ALL_TOPICS):
    """All (topic, stamp, payload) of n_steps steps; payload unique per (topic, step)."""
    out = []
    for k in range(n_steps):
        for i, t in enumerate(topics):
            out.append((t.name, k * TS_NS, f'{t.name}#{k}'.encode()))
    return out


def test_stepwriter_canonical_order_regardless_of_arrival():
    msgs = _step_messages(30)
    canonical = list(msgs)
    rng = np.random.default_rng(11)
    for trial in range(5):
        order = rng.permutation(len(msgs))
        fw = FakeWriter()
        sw = StepWriter(fw, TS_NS)
        assert fw.topics == [(t.name, t.type_name) for t in C.ALL_TOPICS]
        for j in order:
            sw.add(*msgs[j])
        assert fw.records == canonical
        assert sw.written_steps == 30 and sw.next_k == 30 and not sw.pending
        assert sw.flush_all() == 0
        assert fw.records == canonical
        assert all(c == 30 for c in sw.counts.values())


def test_stepwriter_writes_a_step_exactly_when_complete():
    msgs = _step_messages(3)
    n = len(C.ALL_TOPICS)
    fw = FakeWriter()
    sw = StepWriter(fw, TS_NS)
    # all of step 1 and all but the last topic of step 0: nothing can be written yet
    for m in msgs[n:2 * n] + msgs[:n - 1]:
        sw.add(*m)
    assert fw.records == []
    sw.add(*msgs[n - 1])                  # step 0 completes -> steps 0 and 1 written
    assert fw.records == msgs[:2 * n]
    for m in reversed(msgs[2 * n:]):
        sw.add(*m)
    assert fw.records == msgs


def test_stepwriter_refuses_duplicates_and_bad_stamps():
    msgs = _step_messages(2)
    fw = FakeWriter()
    sw = StepWriter(fw, TS_NS)
    sw.add(*msgs[0])
    with pytest.raises(ValueError, match='second message for step 0'):
        sw.add(*msgs[0])
    for m in msgs[1:len(C.ALL_TOPICS)]:
        sw.add(*m)
    assert sw.next_k == 1
    with pytest.raises(ValueError, match='step 0 arrived after it was written'):
        sw.add(*msgs[1])
    with pytest.raises(ValueError, match='not a multiple of Ts'):
        sw.add('/clock', TS_NS + 1, b'x')
    with pytest.raises(KeyError):
        sw.add('/not/a/topic', TS_NS, b'x')
    assert fw.records == msgs[:len(C.ALL_TOPICS)]


def test_stepwriter_flush_all_keeps_partial_steps():
    msgs = _step_messages(4)
    n = len(C.ALL_TOPICS)
    step = [msgs[k * n:(k + 1) * n] for k in range(4)]
    drop = {(1, 3), (3, 0), (3, 5), (3, 9)}          # (step, topic index) never delivered
    fw = FakeWriter()
    sw = StepWriter(fw, TS_NS)
    rng = np.random.default_rng(2)
    arrivals = [m for k in range(4) for i, m in enumerate(step[k]) if (k, i) not in drop]
    for j in rng.permutation(len(arrivals)):
        sw.add(*arrivals[j])
    assert fw.records == step[0]                      # step 1 is incomplete: it blocks
    assert sw.flush_all() == 3                        # steps 1, 2, 3 written partially/late
    assert fw.records == arrivals                     # everything received, canonical order
    assert not sw.pending
    assert sw.flush_all() == 0


def test_stepwriter_fast_path_equals_add():
    msgs = _step_messages(5)
    n = len(C.ALL_TOPICS)
    fw1, fw2 = FakeWriter(), FakeWriter()
    s1, s2 = StepWriter(fw1, TS_NS), StepWriter(fw2, TS_NS)
    for k in range(5):
        s1.add_step(k, [m[2] for m in msgs[k * n:(k + 1) * n]])
    for m in reversed(msgs):
        s2.add(*m)
    assert fw1.records == fw2.records == msgs
    assert s1.counts == s2.counts


def test_bags_from_shuffled_arrivals_are_byte_identical(tmp_path):
    """A short simulator run (smoke.yaml, 60 steps): the simulator's own bag (add_step fast
    path) and two bags whose messages arrived in shuffled orders are the same file."""
    pytest.importorskip('mcap')
    import pathlib

    from imftc_bringup.sim import simulate
    from imftc_common.bag import BagWriter
    from imftc_bringup.scenario import load
    scn = load(pathlib.Path(__file__).resolve().parents[2] / 'ros_ws' / 'scenarios'
               / 'smoke.yaml')
    steps = []
    paths = [tmp_path / f'run{i}.mcap' for i in range(3)]
    with BagWriter(paths[0]) as w:
        sw = StepWriter(w, scn.run.Ts_ns, scenario=scn)

        def sink(k, payloads):
            steps.append(payloads)
            sw.add_step(k, payloads)
        simulate(scn, 'ekf', True, sink=sink, n_steps=59)
    assert len(steps) == 60
    msgs = [(t.name, k * scn.run.Ts_ns, p) for k, pl in enumerate(steps)
            for t, p in zip(C.ALL_TOPICS, pl)]
    rng = np.random.default_rng(123)
    for path in paths[1:]:
        order = rng.permutation(len(msgs))
        with BagWriter(path) as w:
            sw = StepWriter(w, scn.run.Ts_ns, scenario=scn)
            for j in order:
                sw.add(*msgs[j])
            assert sw.flush_all() == 0
    blobs = [p.read_bytes() for p in paths]
    assert len(blobs[0]) > 1000
    assert blobs[0] == blobs[1] == blobs[2]


def test_ftc_record_length_matches_the_contract():
    """The controller core packs /control/ftc without importing the contract: same length."""
    from imftc_control.controller import N_FTC_FIELDS
    assert len(C.FTC.fields) == N_FTC_FIELDS
    assert C.FTC.fields[10:] == ('mode', 'phase', 'f1_hz', 'f2_hz', 'f3_hz', 'f4_hz')
