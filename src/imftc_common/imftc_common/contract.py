"""The topic contract: topic names, message types, field layouts, QoS and the CDR codec.

This is the ONE place that defines what travels between nodes. Every node, the monolithic
simulator, the recorder, the replayer and the report use it; none repeats a topic name, a field
order or a QoS setting.

Why a codec of our own instead of rclpy message objects:

* Nodes publish and subscribe *serialized* (raw) CDR. That skips the Python<->C message
  conversion on the lockstep's critical path (a JointState with seven names costs ~20 us per
  conversion) and lets every node validate an incoming payload (size, names, finite values)
  before anything of it reaches the core.
* The monolithic simulator writes the very bytes a graph node would publish, so the graph's bag
  and the simulator's bag can be compared byte for byte.
* ``rclpy.serialization.serialize_message`` (these wheels) leaves uninitialised padding bytes and
  up to 8 trailing garbage bytes in its buffer (measured: JointState with empty velocity/effort,
  76 bytes where the CDR is 68); strict readers (``rosbags``) reject those payloads, and the
  garbage would make bags non-reproducible. Our encoder writes zero padding and exact lengths.

The layout is XCDR1 little-endian with the 4-byte encapsulation header ``00 01 00 00``; 4-byte
and 8-byte primitives are aligned relative to the start of the body (after the header), as
Fast-CDR does. The test-suite checks every encoder byte for byte against the ``rosbags``
serializer and decodes with rclpy, ``rosbags`` and ``mcap-ros2-support``.

Messages carry values in ``JointState.position`` (velocity and effort empty) with one name per
value, so a bag is self-describing in any ROS tool.
"""
from __future__ import annotations

import collections
import math
import operator
import struct
from dataclasses import dataclass, field

from imftc_common.extensions import observer_names

CDR_HEADER = b'\x00\x01\x00\x00'
NS_PER_S = 1_000_000_000


class ContractError(ValueError):
    """A payload that does not follow the contract (size, names, non-finite value, stamp)."""


# ---------------------------------------------------------------------------------------------
# Topics. `fields` is the exact order of JointState names / Vector3 components.
# ---------------------------------------------------------------------------------------------
def _as_is(values):
    return values


@dataclass(frozen=True)
class Topic:
    """One contract topic. Its values travel as a tuple in `fields` order; code reads them by
    name through what is generated from `fields` here (never by a literal position), so that
    reordering `fields` cannot feed a wrong signal anywhere (tests/unit/test_contract.py):

    * ``idx``: the field -> position namespace, ``C.FTC.idx.f_next_alpha`` (an int: on the hot
      path, bind it once to a module constant; reading it costs what a literal costs);
    * ``record``: a NamedTuple class, ``C.FTC.record._make(values).f_next_alpha``, for code off
      the hot path (building one costs ~10x a tuple literal);
    * ``take(*names)`` / ``put(*names)``: converters between this order and a core object's
      own positional order (identity, i.e. free, while the two agree);
    * ``payload_dtype(topic)``: a numpy structured dtype of the CDR payload, for bulk reading.
    """
    name: str
    type_name: str          # ROS 2 type as 'pkg/msg/Type'
    kind: str               # codec: 'joint_state' | 'vector3' | 'wrench_torque_z' | 'clock'
    fields: tuple = ()
    doc: str = ''
    idx: tuple = field(init=False, repr=False, compare=False)
    record: type = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        rec = collections.namedtuple(self.name.strip('/').replace('/', '_') or 'values',
                                     self.fields, rename=False)
        object.__setattr__(self, 'record', rec)
        object.__setattr__(self, 'idx', rec._make(range(len(self.fields))))

    def take(self, *names):
        """values (this topic's order) -> a tuple whose first positions are `names`: what a core
        object reading by position expects. The identity while `names` is a prefix of
        `fields`."""
        unknown = [n for n in names if n not in self.fields]
        if unknown:
            raise ValueError(f'{self.name}: no field(s) {unknown} (fields {self.fields})')
        if tuple(names) == self.fields[:len(names)]:
            return _as_is
        pos = [self.fields.index(n) for n in names]
        if len(pos) == 1:
            return lambda values: (values[pos[0]],)
        return operator.itemgetter(*pos)

    def put(self, *names):
        """A tuple in the order `names` (all fields, a producer's own order) -> this topic's
        order. The identity while the two orders agree."""
        if sorted(names) != sorted(self.fields):
            raise ValueError(f'{self.name}: producer fields {names} are not {self.fields}')
        if tuple(names) == self.fields:
            return _as_is
        return operator.itemgetter(*(names.index(n) for n in self.fields))


CLOCK = Topic('/clock', 'rosgraph_msgs/msg/Clock', 'clock', ('t',), 'simulation time of step k')
MOTOR_STATE = Topic(
    '/motor/state', 'sensor_msgs/msg/JointState', 'joint_state',
    ('i_s_alpha', 'i_s_beta', 'phi_r_alpha', 'phi_r_beta', 'omega', 'theta', 'torque_e',
     'Rs', 'Rr'),
    'true plant state at t_k [A, A, Wb, Wb, rad/s, rad, N.m] and Rs, Rr over [t_k, t_k+Ts]')
CURRENT_MEASURED = Topic(
    '/motor/current_measured', 'geometry_msgs/msg/Vector3Stamped', 'vector3',
    ('i_alpha', 'i_beta', 'i_zero'),
    'measured stator current at t_k (x = alpha, y = beta) and the zero sequence of the three '
    'phase sensors (m_a + m_b + m_c)/3 (z; 0 for a healthy star-connected machine) [A]')
FAULT_TRUTH = Topic(
    '/fault/truth', 'sensor_msgs/msg/JointState', 'joint_state',
    ('e_alpha', 'e_beta', 'e_a', 'e_b', 'e_c', 'f_s1', 'f_s2'),
    'injected sensor error per channel [A] and eq. 1 dynamics fault [A/s] at t_k')
ESTIMATE = Topic(
    '/observer/estimate', 'sensor_msgs/msg/JointState', 'joint_state',
    ('i_s_alpha', 'i_s_beta', 'phi_r_alpha', 'phi_r_beta', 'omega', 'i_pred_alpha',
     'i_pred_beta'),
    'observer posterior at t_k and its a-priori current prediction; frame_id = observer name')
VOLTAGE = Topic(
    '/control/voltage', 'geometry_msgs/msg/Vector3Stamped', 'vector3',
    ('u_alpha', 'u_beta', 'unused'), 'stator voltage held over [t_k, t_k+Ts] [V]')
FTC = Topic(
    '/control/ftc', 'sensor_msgs/msg/JointState', 'joint_state',
    ('residual', 'detected', 'f_hat_alpha', 'f_hat_beta', 'f_next_alpha', 'f_next_beta',
     'd_next_alpha', 'd_next_beta', 'u_ad_alpha', 'u_ad_beta', 'mode', 'phase',
     'f1_hz', 'f2_hz', 'f3_hz', 'f4_hz'),
    'eq. 39 residual, latched detection, sensor-fault estimate at t_k and predicted for '
    't_k+1 [A], dynamics-fault estimate for the next period [A/s], eq. 43 voltage [V]; '
    'mode (FTC_MODES index), isolated phase (0 none, 1-3 = a-c), identified fault '
    'frequencies [Hz] (ftc.frequencies_hz: auto; 0 = none)')
# /control/ftc 'mode' values
FTC_MODES = ('monitoring', 'sensor_exosystem', 'dynamics_compensation', 'two_sensors')
REFERENCE = Topic(
    '/reference', 'sensor_msgs/msg/JointState', 'joint_state',
    ('omega_ref', 'd_omega_ref', 'dd_omega_ref', 'phi_ref', 'd_phi_ref', 'dd_phi_ref'),
    'driver speed reference and flux reference with derivatives at t_k')
LOAD_TORQUE = Topic(
    '/ev/load_torque', 'geometry_msgs/msg/WrenchStamped', 'wrench_torque_z', ('T_L',),
    'load torque at the motor shaft for [t_k, t_k+Ts] (torque.z) [N.m]')
EV_STATE = Topic(
    '/ev/state', 'sensor_msgs/msg/JointState', 'joint_state',
    ('V_v', 'V_w', 'omega_w', 'slip', 'F_L', 'F_r', 'F_ad', 'F_ro', 'F_pr', 'F_sf', 'P_v'),
    'vehicle state at t_k [m/s, m/s, rad/s, -, N x6, W]')

ALL_TOPICS = (CLOCK, MOTOR_STATE, CURRENT_MEASURED, FAULT_TRUTH, ESTIMATE, VOLTAGE, FTC,
              REFERENCE, LOAD_TORQUE, EV_STATE)
BY_NAME = {t.name: t for t in ALL_TOPICS}

# the registered observers (imftc_observers.registry), injected by package metadata
OBSERVER_NAMES = observer_names()

# Control topic (not recorded): the observer hand-over of a runtime swap or a fail-over. The
# observer being deactivated publishes its last estimate and the first step it did NOT compute
# (next_step); the observer being activated starts there from that estimate (bumpless).
# failover = 1: the sender stopped on a failure (it raised): the standby takes over at once,
# without waiting for an activation. frame_id = old name.
HANDOVER = Topic(
    '/observer/handover', 'sensor_msgs/msg/JointState', 'joint_state',
    ESTIMATE.fields + ('next_step', 'failover'), 'last estimate of the deactivated observer')
# Control topic (not recorded as such): after a fail-over from a dead process, the standby
# re-sends the estimates of the dead observer it holds, unchanged, for the recorder: a reader
# slower than the controller may not have received them when the process died (their writer
# died with it). The recorder writes those it lacks into /observer/estimate, ignores the others.
ESTIMATE_RESEND = Topic(
    '/observer/estimate_resend', ESTIMATE.type_name, 'joint_state', ESTIMATE.fields,
    'estimates of a dead observer, re-sent by its successor')


# ---------------------------------------------------------------------------------------------
# QoS: reliable + keep-all so that no step is ever dropped (a full history blocks the writer
# instead of overwriting), volatile because every participant is matched before step 0.
# ---------------------------------------------------------------------------------------------
QOS_SETTINGS = dict(reliability='reliable', durability='volatile', history='keep_all', depth=0)


def qos_profile():
    """rclpy QoSProfile of every data topic (imported lazily: the codec has no ROS import)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=0,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def msg_class(type_name: str):
    """The rclpy message class of 'pkg/msg/Type' (for typed publishers of raw bytes)."""
    import importlib
    pkg, _, cls = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), cls)


# ---------------------------------------------------------------------------------------------
# CDR codec
# ---------------------------------------------------------------------------------------------
def _pad(n: int, align: int) -> int:
    return (-n) % align


def _cdr_string(s: str, offset: int) -> bytes:
    """A CDR string starting at body offset `offset` (which must be 4-aligned)."""
    raw = s.encode('utf-8') + b'\x00'
    out = struct.pack('<I', len(raw)) + raw
    return out + b'\x00' * _pad(offset + len(out), 4)


def stamp_to_ns(sec: int, nanosec: int) -> int:
    return sec * NS_PER_S + nanosec


_STAMP = struct.Struct('<iI')


def stamp_of(data: bytes) -> int:
    """The header stamp (ns) of any contract payload: every type starts with it.

    A payload too short to hold one is a ContractError (struct.error is not a ValueError: the
    recorder, which checks only the envelope, would die of it)."""
    try:
        sec, nsec = _STAMP.unpack_from(data, 4)
    except struct.error:
        raise ContractError(f'payload of {len(data)} bytes is too short for a stamp') from None
    return sec * NS_PER_S + nsec


def _bad_header(data: bytes) -> ContractError:
    return ContractError(f'encapsulation header {bytes(data[:4]).hex()} '
                         f'(expected {CDR_HEADER.hex()}: CDR little-endian)')


class JointStateCodec:
    """Encoder/decoder for one JointState layout (fixed names, fixed frame_id)."""

    def __init__(self, fields, frame_id: str = ''):
        self.fields = tuple(fields)
        self.n = len(self.fields)
        self.frame_id = frame_id
        off = 8  # after stamp
        pre = _cdr_string(frame_id, off)
        off += len(pre)
        names = struct.pack('<I', self.n)
        off += 4
        for name in self.fields:
            s = _cdr_string(name, off)
            names += s
            off += len(s)
        count = struct.pack('<I', self.n)
        off += 4
        pad = b'\x00' * _pad(off, 8)
        off += len(pad)
        self._prefix = pre + names + count + pad  # constant bytes between stamp and values
        self._values = struct.Struct('<%dd' % self.n)
        self._tail = b'\x00' * 8  # empty velocity[] and effort[] counts
        self.size = 4 + 8 + len(self._prefix) + self._values.size + 8
        self.value_offsets = tuple(12 + len(self._prefix) + 8 * i for i in range(self.n))
        self._stamp = struct.Struct('<iI')

    def encode(self, stamp_ns: int, values) -> bytes:
        sec, nsec = divmod(stamp_ns, NS_PER_S)
        return (CDR_HEADER + self._stamp.pack(sec, nsec) + self._prefix
                + self._values.pack(*values) + self._tail)

    def decode(self, data: bytes):
        """(stamp_ns, values tuple). Raises ContractError on any deviation from the layout."""
        if len(data) != self.size:
            raise ContractError(f'expected {self.size} bytes, got {len(data)}')
        start = 12
        end = start + len(self._prefix)
        if data[start:end] != self._prefix:
            raise ContractError(f'field names/frame_id differ from {self.fields} '
                                f'(frame_id {self.frame_id!r})')
        if data[:4] != CDR_HEADER:
            raise _bad_header(data)
        values = self._values.unpack_from(data, end)
        sec, nsec = self._stamp.unpack_from(data, 4)
        return stamp_to_ns(sec, nsec), values


class JointStateAnyFrame:
    """Decoder for a JointState whose frame_id varies (the observer estimate names its maker)."""

    def __init__(self, fields, frame_ids):
        self.codecs = {f: JointStateCodec(fields, f) for f in frame_ids}
        self.fields = tuple(fields)
        sizes = {c.size for c in self.codecs.values()}
        # the payload size when every frame_id gives the same one ('lo', 'ekf': both strings
        # pad to 8 bytes), so that an envelope check needs no frame_id; None otherwise
        self.size = sizes.pop() if len(sizes) == 1 else None

    def encoder(self, frame_id: str) -> JointStateCodec:
        return self.codecs[frame_id]

    def size_of(self, data: bytes):
        """The payload size of the frame_id `data` names (None: unknown or too short), for an
        envelope check where the frame_ids' sizes differ ('mras' pads to 4 bytes more)."""
        codec = self.codecs.get(self._frame(data)) if len(data) >= 16 else None
        return None if codec is None else codec.size

    @staticmethod
    def _frame(data: bytes) -> str:
        n = struct.unpack_from('<I', data, 12)[0]
        return bytes(data[16:16 + max(n - 1, 0)]).decode('utf-8', 'replace')

    def decode(self, data: bytes):
        """(stamp_ns, values, frame_id)."""
        if len(data) >= 16:
            frame = self._frame(data)
            codec = self.codecs.get(frame)
            if codec is not None:
                stamp, values = codec.decode(data)
                return stamp, values, frame
            raise ContractError(f'unknown frame_id {frame!r} (expected one of '
                                f'{sorted(self.codecs)})')
        raise ContractError(f'payload of {len(data)} bytes is too short')


class Vector3StampedCodec:
    """geometry_msgs/Vector3Stamped with empty frame_id: x, y, z."""

    def __init__(self, fields=('x', 'y', 'z')):
        self.fields = tuple(fields)
        pre = _cdr_string('', 8)                     # 8 bytes: len=1, '\0', 3 pad
        pad = b'\x00' * _pad(8 + len(pre), 8)        # align the doubles to 8
        self._prefix = pre + pad
        self._stamp = struct.Struct('<iI')
        self._values = struct.Struct('<3d')
        self.size = 4 + 8 + len(self._prefix) + 24
        self.value_offsets = tuple(12 + len(self._prefix) + 8 * i for i in range(3))

    def encode(self, stamp_ns: int, values) -> bytes:
        sec, nsec = divmod(stamp_ns, NS_PER_S)
        x, y = values[0], values[1]
        z = values[2] if len(values) > 2 else 0.0
        return CDR_HEADER + self._stamp.pack(sec, nsec) + self._prefix + self._values.pack(x, y, z)

    def decode(self, data: bytes):
        if len(data) != self.size:
            raise ContractError(f'expected {self.size} bytes, got {len(data)}')
        if data[:4] != CDR_HEADER:
            raise _bad_header(data)
        if data[12:12 + len(self._prefix)] != self._prefix:
            raise ContractError('unexpected frame_id (must be empty)')
        sec, nsec = self._stamp.unpack_from(data, 4)
        return stamp_to_ns(sec, nsec), self._values.unpack_from(data, 12 + len(self._prefix))


class WrenchTorqueZCodec:
    """geometry_msgs/WrenchStamped carrying only torque.z (force and torque.x/y zero)."""

    def __init__(self, fields=('T_L',)):
        self.fields = tuple(fields)
        self._inner = Vector3StampedCodec()
        self._prefix = self._inner._prefix
        self._stamp = struct.Struct('<iI')
        self._values = struct.Struct('<6d')
        self.size = 4 + 8 + len(self._prefix) + 48
        self.value_offsets = (12 + len(self._prefix) + 40,)    # torque.z

    def encode(self, stamp_ns: int, values) -> bytes:
        sec, nsec = divmod(stamp_ns, NS_PER_S)
        return (CDR_HEADER + self._stamp.pack(sec, nsec) + self._prefix
                + self._values.pack(0.0, 0.0, 0.0, 0.0, 0.0, values[0]))

    def decode(self, data: bytes):
        if len(data) != self.size:
            raise ContractError(f'expected {self.size} bytes, got {len(data)}')
        if data[:4] != CDR_HEADER:
            raise _bad_header(data)
        if data[12:12 + len(self._prefix)] != self._prefix:
            raise ContractError('unexpected frame_id (must be empty)')
        sec, nsec = self._stamp.unpack_from(data, 4)
        v = self._values.unpack_from(data, 12 + len(self._prefix))
        if any(v[:5]):
            raise ContractError('only torque.z may be non-zero')
        return stamp_to_ns(sec, nsec), (v[5],)


class ClockCodec:
    """rosgraph_msgs/Clock."""

    fields = ('t',)
    size = 12
    value_offsets = ()      # t is the stamp itself

    def __init__(self):
        self._stamp = struct.Struct('<iI')

    def encode(self, stamp_ns: int, values=()) -> bytes:
        sec, nsec = divmod(stamp_ns, NS_PER_S)
        return CDR_HEADER + self._stamp.pack(sec, nsec)

    def decode(self, data: bytes):
        if len(data) != self.size:
            raise ContractError(f'expected {self.size} bytes, got {len(data)}')
        if data[:4] != CDR_HEADER:
            raise _bad_header(data)
        sec, nsec = self._stamp.unpack_from(data, 4)
        t = stamp_to_ns(sec, nsec)
        return t, (t / NS_PER_S,)


def codec(topic: Topic):
    """The codec of a topic (observer estimates: a decoder accepting every observer name)."""
    if topic is ESTIMATE or topic is HANDOVER or topic is ESTIMATE_RESEND:
        return JointStateAnyFrame(topic.fields, OBSERVER_NAMES)
    if topic.kind == 'joint_state':
        return JointStateCodec(topic.fields)
    if topic.kind == 'vector3':
        return Vector3StampedCodec(topic.fields)
    if topic.kind == 'wrench_torque_z':
        return WrenchTorqueZCodec(topic.fields)
    if topic.kind == 'clock':
        return ClockCodec()
    raise KeyError(topic.kind)


def payload_dtype(topic: Topic, frame_id: str = ''):
    """numpy structured dtype of one CDR payload of `topic` (with that frame_id): 'sec',
    'nsec' of the stamp and one '<f8' per value field, by name, at the codec's offsets (a
    Clock has no value field: t is the stamp). Every byte the dtype does not name is constant
    for the layout (constant_bytes). numpy is imported here only: nodes do not need it."""
    import numpy as np
    enc = codec(topic)
    if isinstance(enc, JointStateAnyFrame):
        enc = enc.encoder(frame_id)
    names = list(topic.fields[:len(enc.value_offsets)])
    return np.dtype({'names': ['sec', 'nsec'] + names,
                     'formats': ['<i4', '<u4'] + ['<f8'] * len(names),
                     'offsets': [4, 8] + list(enc.value_offsets), 'itemsize': enc.size})


def constant_bytes(topic: Topic, frame_id: str = ''):
    """(positions, bytes) of the payload bytes that payload_dtype does not name: the same in
    every valid payload of the layout (header, frame_id, names, counts, padding, zeros)."""
    import numpy as np
    dt = payload_dtype(topic, frame_id)
    enc = codec(topic)
    if isinstance(enc, JointStateAnyFrame):
        enc = enc.encoder(frame_id)
    blob = np.frombuffer(enc.encode(0, [0.0] * len(topic.fields)), np.uint8)
    const = np.ones(dt.itemsize, bool)
    for name in dt.names:
        off = dt.fields[name][1]
        const[off:off + dt.fields[name][0].itemsize] = False
    pos = np.flatnonzero(const)
    return pos, blob[pos]


def check_finite(topic: Topic, values) -> None:
    """Refuse NaN/inf: a non-finite value must never reach a core object.

    One fsum per message: it is non-finite iff some value is (or the sum overflows, which no
    physical value of this drive comes near); only then is the culprit looked for. fsum does
    not return inf/nan for those: it raises ValueError for inf + -inf and OverflowError when a
    partial sum overflows ([1e308, 1e308]); both mean "not finite" here and must become a
    ContractError (the lockstep refuses and logs ContractErrors; anything else kills the node).
    The try costs nothing on the valid path (zero-cost exceptions, Python 3.11).
    """
    try:
        if math.isfinite(math.fsum(values)):
            return
    except (ValueError, OverflowError):
        pass
    for name, v in zip(topic.fields, values):
        if not math.isfinite(v):
            raise ContractError(f'{topic.name}: field {name} is {v!r}')
    raise ContractError(f'{topic.name}: values overflow ({values!r})')


def decode_checked(topic: Topic, dec, data: bytes):
    """Decode and validate a payload; returns (stamp_ns, values[, frame_id])."""
    try:
        out = dec.decode(bytes(data))
    except ContractError as e:
        raise ContractError(f'{topic.name}: {e}') from None
    check_finite(topic, out[1])
    return out
