"""MCAP bag layer (imftc_common.bag): rosbag2 compatibility, round trip, crash safety.

Not physics: every comparison here is exact (CDR is a lossless byte encoding and the formats are
byte strings), so no tolerances are needed.  Test payloads are produced with ``rosbags``' own CDR
serializer from rclpy message objects, because ``rclpy.serialization.serialize_message`` returns
buffers with uninitialised padding/trailing bytes that strict readers reject.
"""
import array
import os
import pathlib
import shutil
import signal
import struct
import subprocess
import sys
import textwrap

import pytest

if not os.environ.get('AMENT_PREFIX_PATH') and os.path.isdir(
        os.path.join(sys.prefix, 'share', 'ament_index')):
    os.environ['AMENT_PREFIX_PATH'] = sys.prefix  # the venv is the ament prefix here

np = pytest.importorskip('numpy')
pytest.importorskip('rclpy')
pytest.importorskip('rosbags')
pytest.importorskip('mcap_ros2')

from builtin_interfaces.msg import Time  # noqa: E402
from geometry_msgs.msg import Vector3Stamped, WrenchStamped  # noqa: E402
from mcap.reader import NonSeekingReader, make_reader  # noqa: E402
from mcap.stream_reader import StreamReader  # noqa: E402
from mcap.writer import CompressionType, Writer  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.rosbag2.metadata import parse_qos  # noqa: E402
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from imftc_common.bag import (  # noqa: E402
    BagError,
    BagReader,
    BagWriter,
    message_definition,
    offered_qos_profiles_yaml,
    type_hash,
)

TS = get_typestore(Stores.ROS2_JAZZY)
SEP = '=' * 80 + '\n'
def _share(pkg):
    from ament_index_python.packages import get_package_share_directory
    return pathlib.Path(get_package_share_directory(pkg)).parent

TYPES = {
    '/clock': 'rosgraph_msgs/msg/Clock',
    '/motor/state': 'sensor_msgs/msg/JointState',
    '/motor/current_measured': 'geometry_msgs/msg/Vector3Stamped',
    '/ev/load_torque': 'geometry_msgs/msg/WrenchStamped',
}


def msg_text(pkg, name):
    return (_share(pkg) / pkg / 'msg' / f'{name}.msg').read_bytes().decode()


# ---------------------------------------------------------------------------------------------
# test data: rclpy messages -> exact CDR through rosbags
# ---------------------------------------------------------------------------------------------

def ros_type_name(msg):
    cls = type(msg)
    return f'{cls.__module__.split(".")[0]}/msg/{cls.__name__}'


def to_rosbags(msg):
    """Copy an rclpy message into the rosbags class of the same type."""
    kw = {}
    for field in msg.get_fields_and_field_types():
        v = getattr(msg, field)
        if hasattr(v, 'get_fields_and_field_types'):
            v = to_rosbags(v)
        elif isinstance(v, (array.array, np.ndarray)):
            v = np.asarray(v)
        elif isinstance(v, list) and v and hasattr(v[0], 'get_fields_and_field_types'):
            v = [to_rosbags(x) for x in v]
        kw[field] = v
    return TS.types[ros_type_name(msg)](**kw)


def exact_cdr(msg):
    return bytes(TS.serialize_cdr(to_rosbags(msg), ros_type_name(msg)))


def assert_same(expected, got, where='msg'):
    """Field-by-field exact comparison of an rclpy message with any decoded object."""
    for field in expected.get_fields_and_field_types():
        e, g = getattr(expected, field), getattr(got, field)
        if hasattr(e, 'get_fields_and_field_types'):
            assert_same(e, g, f'{where}.{field}')
        elif isinstance(e, (array.array, np.ndarray, list)):
            assert list(e) == list(g), f'{where}.{field}: {list(e)} != {list(g)}'
        else:
            assert e == g, f'{where}.{field}: {e!r} != {g!r}'


def stamp(ns):
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def make_messages(steps=60, dt_ns=1_000_000, t0_ns=5 * 10**9):
    """[(topic, stamp_ns, rclpy msg)] for ``steps`` lockstep steps of the topic contract."""
    out = []
    for k in range(steps):
        t = t0_ns + k * dt_ns
        clk = Clock(clock=stamp(t))
        js = JointState()
        js.header.stamp = stamp(t)
        js.header.frame_id = 'plant'
        js.name = ['i_s_alpha', 'i_s_beta', 'omega']
        js.position = [0.1 * k, -0.2 * k, 3.0 + k / 7.0]   # velocity/effort stay EMPTY
        cur = Vector3Stamped()
        cur.header.stamp = stamp(t)
        cur.header.frame_id = 'injector'
        cur.vector.x, cur.vector.y, cur.vector.z = 1.5 * k, -0.5 * k, 0.0
        load = WrenchStamped()
        load.header.stamp = stamp(t)
        load.header.frame_id = 'shaft'
        load.wrench.torque.z = 12.25 + 0.01 * k
        load.wrench.force.x = -1.0 * k
        out += [('/clock', t, clk), ('/motor/state', t, js),
                ('/motor/current_measured', t, cur), ('/ev/load_torque', t, load)]
    return out


def write_bag(path, msgs, **kw):
    with BagWriter(path, **kw) as bag:
        for topic, type_name in TYPES.items():
            bag.add_topic(topic, type_name)
        for topic, t, m in msgs:
            bag.write(topic, t, exact_cdr(m))
    return path


@pytest.fixture(scope='module')
def msgs():
    return make_messages()


@pytest.fixture(scope='module')
def bag_path(tmp_path_factory, msgs):
    # small chunks so that the file has several chunks and message index records
    return write_bag(tmp_path_factory.mktemp('bag') / 'run.mcap', msgs, chunk_size=2048)


# ---------------------------------------------------------------------------------------------
# formats matched against rosbag2 (jazzy)
# ---------------------------------------------------------------------------------------------

def test_definition_reproduces_rosbag2_unit_test(tmp_path, monkeypatch):
    """rosbag2_cpp test_local_message_definition_source.cpp, can_find_msg_deps, verbatim."""
    prefix = tmp_path / 'prefix'
    (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages').mkdir(parents=True)
    (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
     / 'rosbag2_test_msgdefs').write_text('')
    msgdir = prefix / 'share' / 'rosbag2_test_msgdefs' / 'msg'
    msgdir.mkdir(parents=True)
    (msgdir / 'ComplexMsg.msg').write_text('rosbag2_test_msgdefs/BasicMsg b\n')
    (msgdir / 'BasicMsg.msg').write_text('float32 c\n')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(prefix))
    assert message_definition('rosbag2_test_msgdefs/ComplexMsg') == (
        'rosbag2_test_msgdefs/BasicMsg b\n'
        '\n'
        '================================================================================\n'
        'MSG: rosbag2_test_msgdefs/BasicMsg\n'
        'float32 c\n')
    with pytest.raises(BagError, match="rosbag2_test_msgdefs/msg/UnknownMessage"):
        message_definition('rosbag2_test_msgdefs/msg/UnknownMessage')
    with pytest.raises(BagError, match="not_found_msgdefs_pkg"):
        message_definition('not_found_msgdefs_pkg/msg/UnknownMessage')


def test_definition_of_joint_state_and_wrench_stamped():
    # JointState depends on std_msgs/Header (as written in the .msg), Header on Time
    expected = (msg_text('sensor_msgs', 'JointState')
                + '\n' + SEP + 'MSG: std_msgs/Header\n' + msg_text('std_msgs', 'Header')
                + '\n' + SEP + 'MSG: builtin_interfaces/Time\n'
                + msg_text('builtin_interfaces', 'Time'))
    assert message_definition('sensor_msgs/msg/JointState') == expected
    assert message_definition('sensor_msgs/JointState') == expected
    # unqualified 'Wrench'/'Vector3' get the package prefix; deps sorted (std::set), depth
    # first, each type once although Wrench uses Vector3 twice
    text = message_definition('geometry_msgs/msg/WrenchStamped')
    headers = [line for line in text.split('\n') if line.startswith('MSG: ')]
    assert headers == ['MSG: geometry_msgs/Wrench', 'MSG: geometry_msgs/Vector3',
                       'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']
    assert text.startswith(msg_text('geometry_msgs', 'WrenchStamped') + '\n' + SEP)
    assert text.count(SEP) == 4


@pytest.mark.parametrize('type_name', sorted(set(TYPES.values())))
def test_definition_is_complete_and_matches_type_hash(type_name):
    """Parsing the stored text (as rosbags does) reproduces the installed RIHS01 hash."""
    ts = get_typestore(Stores.EMPTY)
    ts.register(get_types_from_msg(message_definition(type_name), type_name))
    assert ts.hash_rihs01(type_name) == type_hash(type_name)
    assert type_hash(type_name).startswith('RIHS01_') and len(type_hash(type_name)) == 71


def test_unknown_types_fail_with_one_line_naming_the_type():
    for bad in ('sensor_msgs/msg/NoSuchType', 'no_such_pkg/msg/Foo', 'garbage'):
        with pytest.raises(BagError) as err:
            message_definition(bad)
        assert bad in str(err.value) and '\n' not in str(err.value)
    with pytest.raises(BagError, match='sensor_msgs/msg/NoSuchType'):
        type_hash('sensor_msgs/msg/NoSuchType')


def test_qos_yaml_is_yaml_cpp_dump_of_the_contract_profile():
    # qos.cpp convert<rclcpp::QoS>::encode, version 9, serialised by YAML::Dump (no final newline)
    assert offered_qos_profiles_yaml() == (
        '- history: keep_all\n'
        '  depth: 0\n'
        '  reliability: reliable\n'
        '  durability: volatile\n'
        '  deadline:\n'
        '    sec: 9223372036\n'
        '    nsec: 854775807\n'
        '  lifespan:\n'
        '    sec: 9223372036\n'
        '    nsec: 854775807\n'
        '  liveliness: automatic\n'
        '  liveliness_lease_duration:\n'
        '    sec: 9223372036\n'
        '    nsec: 854775807\n'
        '  avoid_ros_namespace_conventions: false')
    (q,) = parse_qos(offered_qos_profiles_yaml())  # rosbags' parser (MCAP channel metadata)
    assert (q.history.name, q.reliability.name, q.durability.name, q.liveliness.name) == (
        'KEEP_ALL', 'RELIABLE', 'VOLATILE', 'AUTOMATIC')
    # it is the contract's QoS (the one every data topic is published with)
    from imftc_common import contract as C
    p = C.qos_profile()
    assert (p.history.name, p.reliability.name, p.durability.name, p.depth) == (
        'KEEP_ALL', 'RELIABLE', 'VOLATILE', 0)
    other = offered_qos_profiles_yaml(dict(C.QOS_SETTINGS, history='keep_last', depth=5))
    assert other.startswith('- history: keep_last\n  depth: 5\n')


# ---------------------------------------------------------------------------------------------
# the bag as seen by the other readers
# ---------------------------------------------------------------------------------------------

def test_rosbags_anyreader_decodes_every_message(bag_path, msgs):
    with AnyReader([bag_path]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TYPES
        got = [(c.topic, t, reader.deserialize(raw, c.msgtype))
               for c, t, raw in reader.messages()]
    assert len(got) == len(msgs)
    for (topic, t, expected), (gtopic, gt, decoded) in zip(msgs, got):
        assert (gtopic, gt) == (topic, t)
        assert_same(expected, decoded, topic)


def test_mcap_ros2_decoder_decodes_every_message(bag_path, msgs):
    with open(bag_path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()], validate_crcs=True)
        assert reader.get_header().profile == 'ros2'
        got = list(reader.iter_decoded_messages(log_time_order=True))
    assert len(got) == len(msgs)
    for (topic, t, expected), (schema, channel, message, decoded) in zip(msgs, got):
        assert (channel.topic, message.log_time, message.publish_time) == (topic, t, t)
        assert schema.name == TYPES[topic] and schema.encoding == 'ros2msg'
        assert channel.message_encoding == 'cdr'
        assert_same(expected, decoded, topic)


def test_exact_cdr_is_what_rclpy_reads(msgs):
    """The rosbags payloads deserialise in rclpy to the original messages."""
    from rclpy.serialization import deserialize_message, serialize_message
    for topic, _t, m in msgs[:8]:
        cdr = exact_cdr(m)
        assert cdr[:4] == b'\x00\x01\x00\x00'
        assert_same(m, deserialize_message(cdr, type(m)), topic)
        assert len(serialize_message(m)) >= len(cdr)  # rclpy may append garbage, never less


def test_schemas_and_channel_metadata(bag_path):
    with open(bag_path, 'rb') as f:
        summary = make_reader(f).get_summary()
    assert len(summary.schemas) == 4  # one schema per type
    for ch in summary.channels.values():
        schema = summary.schemas[ch.schema_id]
        assert schema.name == TYPES[ch.topic]
        assert schema.data.decode() == message_definition(schema.name)
        assert set(ch.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
        assert ch.metadata['offered_qos_profiles'] == offered_qos_profiles_yaml()
        assert ch.metadata['topic_type_hash'] == type_hash(schema.name)
        assert ch.metadata['topic_type_hash'] == TS.hash_rihs01(schema.name)
    assert summary.statistics.message_count == 4 * 60
    assert len(summary.chunk_indexes) > 3


def test_file_validates_with_crcs_and_sequences(bag_path):
    # whole-file sequential read with data-section and chunk CRC validation
    with open(bag_path, 'rb') as f:
        records = list(StreamReader(f, validate_crcs=True).records)
    seqs = {}
    for r in records:
        if type(r).__name__ == 'Message':
            seqs.setdefault(r.channel_id, []).append(r.sequence)
    # every Message Index entry (used by mcap C++'s indexed reader) points at its message
    with open(bag_path, 'rb') as f:
        raw = None
        n_index = 0
        for r in StreamReader(f, emit_chunks=True).records:
            if type(r).__name__ == 'Chunk':
                import zstandard
                raw = zstandard.decompress(r.data, r.uncompressed_size)
            elif type(r).__name__ == 'MessageIndex':
                for t, off in r.records:
                    op, _len, ch, _seq, log_time = struct.unpack_from('<BQHIQ', raw, off)
                    assert (op, ch, log_time) == (5, r.channel_id, t)
                    n_index += 1
    assert n_index == sum(len(s) for s in seqs.values())
    assert all(s == list(range(1, len(s) + 1)) for s in seqs.values())
    assert type(records[0]).__name__ == 'Header' and type(records[-1]).__name__ == 'Footer'


# ---------------------------------------------------------------------------------------------
# BagReader
# ---------------------------------------------------------------------------------------------

def test_bagreader_round_trip(bag_path, msgs):
    with BagReader(bag_path) as r:
        assert r.topics() == TYPES
        assert r.counts() == {t: 60 for t in TYPES}
        got = list(r.messages())
        assert got == [(t, TYPES[t], s, exact_cdr(m)) for t, s, m in msgs]
        assert [g[0] for g in r.messages(['/clock'])] == ['/clock'] * 60
        assert not r.truncated


def test_out_of_order_writes_come_back_in_log_time_order(tmp_path):
    """Same order as mcap's own reader: by log time, ties in file order."""
    path = tmp_path / 'ooo.mcap'
    rng = np.random.default_rng(7)
    stamps = [int(x) for x in rng.integers(0, 50, size=400)]  # many ties, random order
    with BagWriter(path, chunk_size=512) as bag:
        bag.add_topic('/a', 'rosgraph_msgs/msg/Clock')
        bag.add_topic('/b', 'rosgraph_msgs/msg/Clock')
        for i, s in enumerate(stamps):
            bag.write('/a' if i % 3 else '/b', s, exact_cdr(Clock(clock=stamp(i))))
    with open(path, 'rb') as f:
        ref = [(c.topic, m.log_time, m.data)
               for _s, c, m in make_reader(f).iter_messages(log_time_order=True)]
    got = [(t, s, d) for t, _ty, s, d in BagReader(path).messages()]
    assert got == ref and len(got) == 400
    assert [s for _t, s, _d in got] == sorted(stamps)


def test_empty_bag_and_reader_of_foreign_mcap(tmp_path):
    empty = tmp_path / 'empty.mcap'
    with BagWriter(empty) as bag:
        bag.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
    r = BagReader(empty)
    assert r.topics() == {'/clock': 'rosgraph_msgs/msg/Clock'} and r.counts() == {'/clock': 0}
    assert list(r.messages()) == []
    with AnyReader([empty]) as ar:
        assert list(ar.messages()) == []
    # written by the plain mcap library like rosbag2 does it: schema/channel inside chunks,
    # no compression, sequence 0
    foreign = tmp_path / 'foreign.mcap'
    with open(foreign, 'wb') as f:
        w = Writer(f, compression=CompressionType.NONE)
        w.start(profile='ros2', library='test')
        sid = w.register_schema('rosgraph_msgs/msg/Clock', 'ros2msg',
                                message_definition('rosgraph_msgs/msg/Clock').encode())
        cid = w.register_channel('/clock', 'cdr', sid, {})
        for k in range(5):
            w.add_message(cid, log_time=k, data=exact_cdr(Clock(clock=stamp(k))), publish_time=k)
        w.finish()
    assert [m[2] for m in BagReader(foreign).messages()] == [0, 1, 2, 3, 4]


# ---------------------------------------------------------------------------------------------
# truncated files (killed writer)
# ---------------------------------------------------------------------------------------------

def test_truncated_file_yields_messages_of_complete_chunks(bag_path, msgs, tmp_path):
    data = bag_path.read_bytes()
    with open(bag_path, 'rb') as f:
        summary = make_reader(f).get_summary()
    chunks = sorted(summary.chunk_indexes, key=lambda ci: ci.chunk_start_offset)
    # message counts per chunk, from the message index records (16 bytes per message)
    counts = []
    for ci in chunks:
        n = 0
        for off in ci.message_index_offsets.values():
            length = int.from_bytes(data[off + 11:off + 15], 'little')
            n += length // 16
        counts.append(n)
    assert sum(counts) == len(msgs)
    cuts = {chunks[0].chunk_start_offset - 1, chunks[0].chunk_start_offset + 10,
            chunks[1].chunk_start_offset, chunks[2].chunk_start_offset + 37,
            (chunks[-1].chunk_start_offset + chunks[-1].chunk_length), len(data) - 40,
            len(data) // 2}
    for cut in sorted(cuts):
        trunc = tmp_path / f'cut_{cut}.mcap'
        trunc.write_bytes(data[:cut])
        n_complete = sum(n for ci, n in zip(chunks, counts)
                         if ci.chunk_start_offset + ci.chunk_length <= cut)
        expected = [(t, TYPES[t], s, exact_cdr(m)) for t, s, m in msgs[:n_complete]]
        with pytest.raises(BagError) as err:
            BagReader(trunc)
        assert str(trunc) in str(err.value) and 'truncated' in str(err.value)
        r = BagReader(trunc, allow_truncated=True)
        assert r.truncated
        assert list(r.messages()) == expected, cut
        assert sum(r.counts().values()) == n_complete
        # mcap's own non-seeking reader gets the same messages before it hits the cut
        got = []
        with open(trunc, 'rb') as f:
            try:
                for _s, c, m in NonSeekingReader(f).iter_messages(log_time_order=False):
                    got.append((c.topic, m.log_time))
            except Exception:  # noqa: BLE001 - the cut makes it raise at the end, by design
                pass
        assert got == [(t, s) for t, _ty, s, _d in expected]


CHILD = textwrap.dedent('''
    import os, signal, sys
    sys.path.insert(0, {src!r})
    from imftc_common.bag import BagWriter
    payload = {payload!r}
    # a message record is 31 bytes + its payload: a chunk is written every 1000 messages
    bag = BagWriter({path!r}, chunk_size=1000 * (31 + len(payload)))
    bag.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
    for i in range(3000):
        bag.write('/clock', i, payload)
    for i in range(3000, 3500):     # in memory only: lost by the kill
        bag.write('/clock', i, payload)
    os.kill(os.getpid(), signal.SIGKILL)
''')


def test_killed_writer_leaves_complete_chunks(tmp_path):
    path = tmp_path / 'killed.mcap'
    src = str(pathlib.Path(__file__).resolve().parents[2] / 'src' / 'imftc_common')
    payload = exact_cdr(Clock(clock=stamp(1)))
    proc = subprocess.run([sys.executable, '-c', CHILD.format(src=src, path=str(path),
                                                              payload=payload)],
                          env=dict(os.environ), timeout=120)
    assert proc.returncode == -signal.SIGKILL
    r = BagReader(path, allow_truncated=True)
    got = [s for _t, _ty, s, _d in r.messages()]
    assert got == list(range(3000))  # three written chunks survive, the 500 in memory do not
    assert r.stop_reason is not None  # it reached the end of the file without a footer
    with pytest.raises(BagError, match='truncated'):
        BagReader(path)


# ---------------------------------------------------------------------------------------------
# writer life cycle, errors
# ---------------------------------------------------------------------------------------------

def test_close_is_idempotent_and_write_after_close_fails(tmp_path):
    path = tmp_path / 'c.mcap'
    bag = BagWriter(path)
    bag.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
    bag.write('/clock', 1, exact_cdr(Clock()))
    bag.close()
    bag.close()
    assert bag.closed
    with pytest.raises(BagError, match='after close'):
        bag.write('/clock', 2, exact_cdr(Clock()))
    assert BagReader(path).counts() == {'/clock': 1}
    with pytest.raises(BagError, match='already exists'):
        BagWriter(path)
    BagWriter(path, overwrite=True).close()
    with BagWriter(tmp_path / 'd.mcap') as bag:
        with pytest.raises(BagError, match='unknown topic'):
            bag.write('/nope', 1, b'\x00\x01\x00\x00')
        bag.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        assert bag.add_topic('/clock', 'rosgraph_msgs/msg/Clock') == 1
        with pytest.raises(BagError, match='already added'):
            bag.add_topic('/clock', 'sensor_msgs/msg/JointState')
        with pytest.raises(BagError, match='encapsulation'):
            bag.write('/clock', 1, b'\x12\x34\x56\x78')


def test_metadata_records(tmp_path):
    path = tmp_path / 'meta.mcap'
    info = {'scenario': 'sensor_fault', 'observer': 'ekf', 'Ts_ns': '100000'}
    with BagWriter(path, chunk_size=256) as bag:
        bag.add_metadata('imftc_run', info)
        bag.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        for k in range(50):
            bag.write('/clock', k, exact_cdr(Clock(clock=stamp(k))))
        with pytest.raises(BagError, match='strings'):
            bag.add_metadata('x', {'n': 1})
    assert BagReader(path).metadata() == {'imftc_run': info}
    with open(path, 'rb') as f:
        reader = make_reader(f)
        assert [(m.name, m.metadata) for m in reader.iter_metadata()] == [('imftc_run', info)]
        assert reader.get_summary().statistics.metadata_count == 1
    # also found by the sequential reader of an unfinalised copy
    cut = tmp_path / 'meta_cut.mcap'
    cut.write_bytes(path.read_bytes()[:600])
    assert BagReader(cut, allow_truncated=True).metadata() == {'imftc_run': info}


def test_reader_errors_name_the_path(tmp_path):
    missing = tmp_path / 'missing.mcap'
    garbage = tmp_path / 'garbage.mcap'
    garbage.write_bytes(os.urandom(4096))
    empty = tmp_path / 'empty.mcap'
    empty.write_bytes(b'')
    magic_only = tmp_path / 'magic.mcap'
    magic_only.write_bytes(b'\x89MCAP0\r\n' + b'\xff' * 50)
    for path, what in ((missing, 'no such file'), (garbage, 'not an MCAP'),
                       (empty, 'empty'), (magic_only, 'not an MCAP'),
                       (tmp_path, 'directory')):
        with pytest.raises(BagError) as err:
            BagReader(path)
        msg = str(err.value)
        assert str(path) in msg and what in msg and '\n' not in msg, msg
    # wrong profile / encoding
    other = tmp_path / 'json.mcap'
    with open(other, 'wb') as f:
        w = Writer(f)
        w.start(profile='', library='test')
        w.register_channel('/x', 'json', 0, {})
        w.finish()
    with pytest.raises(BagError, match='profile'):
        BagReader(other)
    enc = tmp_path / 'enc.mcap'
    with open(enc, 'wb') as f:
        w = Writer(f)
        w.start(profile='ros2', library='test')
        sid = w.register_schema('x/msg/Y', 'jsonschema', b'{}')
        w.register_channel('/x', 'json', sid, {})
        w.finish()
    with pytest.raises(BagError, match="encoding 'json'"):
        BagReader(enc)


def test_copy_of_bag_is_byte_identical_for_identical_input(tmp_path, msgs):
    """Determinism (CONVENTIONS): same inputs -> bitwise-same file."""
    a = write_bag(tmp_path / 'a.mcap', msgs, chunk_size=4096)
    b = write_bag(tmp_path / 'b.mcap', msgs, chunk_size=4096)
    assert a.read_bytes() == b.read_bytes()
    shutil.copy(a, tmp_path / 'c.mcap')
    assert BagReader(tmp_path / 'c.mcap').counts() == BagReader(a).counts()
