"""MCAP bag I/O with the ROS 2 profile, byte-compatible with what rosbag2 (Jazzy) writes.

Not in the paper: this is recording infrastructure (DESIGN.md, "Recording and replay").  There is
no rosbag2 in this environment, so the recorder writes MCAP itself and the files must open in
rosbag2 (``ros2 bag info/play x.mcap``), Foxglove, the ``rosbags`` library and
``mcap-ros2-support``.  The formats below were matched against rosbag2's ``jazzy`` branch:

* Schema record (rosbag2_storage_mcap/src/mcap_storage.cpp, ``create_topic``): ``name`` = the
  topic type (``sensor_msgs/msg/JointState``), ``encoding`` = ``ros2msg``, ``data`` = the full
  definition text built by rosbag2_cpp/src/rosbag2_cpp/message_definitions/
  local_message_definition_source.cpp (see :func:`message_definition`).
* Channel record: ``message_encoding`` = ``cdr``; metadata ``offered_qos_profiles`` =
  ``rosbag2_storage::serialize_rclcpp_qos_vector(...)`` (yaml-cpp ``YAML::Dump`` of a sequence of
  profiles, metadata version 9: policies as strings, see :func:`offered_qos_profiles_yaml`) and
  ``topic_type_hash`` = the RIHS01 type hash string.
* Header profile ``ros2``.  rosbag2 also stores a ``rosbag2`` Metadata record (its bag metadata
  YAML); it is optional for readers (rosbag2 ``read_metadata`` rebuilds everything from the
  Statistics record and the channels when it is absent), so it is not written here.

Differences from rosbag2, on purpose: chunks are zstd-compressed by default and carry CRCs (rosbag2
defaults to uncompressed chunks without CRC), the data section CRC is written, and each channel's
messages get a sequence number 1, 2, 3, ... (rosbag2 writes 0).

Payloads are complete CDR byte strings (4-byte encapsulation header ``00 01 00 00`` and a
little-endian XCDR1 body); this module never serialises.  Beware:
``rclpy.serialization.serialize_message`` returns a buffer with uninitialised padding bytes and,
for some messages, 8 extra trailing bytes (a JointState with empty velocity/effort: 76 bytes for a
68-byte CDR); strict readers such as ``rosbags`` reject those payloads.

Crash behaviour of :class:`BagWriter`: the Header, Schema and Channel records are written to the
file as soon as a topic is added, and every finished chunk is written together with its Message
Index records in one ``pwrite``; the chunk being filled lives in memory only.  A writer that is
killed (SIGKILL, OOM, power cut without ``fsync=True``) therefore leaves a file without summary or
footer whose complete chunks are all readable by a non-seeking reader
(``mcap.stream_reader.StreamReader``, ``mcap.reader.NonSeekingReader`` until it reaches the cut, or
``BagReader(path, allow_truncated=True)``); lost are the messages of the chunk in progress (at most
``chunk_size`` bytes, or since the last :meth:`BagWriter.flush`) and any chunk whose write was cut.
Seeking readers (rosbag2, ``rosbags``, ``mcap.reader.SeekingReader``) need the footer and refuse
such a file; rewrite it with :class:`BagReader` + :class:`BagWriter` to repair it.
"""

from __future__ import annotations

import heapq
import json
import operator
import os
import re
import struct
import sys
import threading
import zlib
from array import array
from typing import Dict, Iterable, Iterator, List, Optional, Tuple

from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.opcode import Opcode
from mcap.stream_reader import StreamReader
import mcap

__all__ = [
    'BagError',
    'BagReader',
    'BagWriter',
    'INFINITE_DURATION',
    'message_definition',
    'offered_qos_profiles_yaml',
    'parse_offered_qos_profiles',
    'qos_profiles_yaml',
    'type_hash',
]

_PROJECT_VERSION = '0.1.0'
LIBRARY = f'imftc/{_PROJECT_VERSION} (imftc_common.bag; mcap-python/{mcap.__version__})'

MCAP_MAGIC = b'\x89MCAP0\r\n'
_U64_MAX = (1 << 64) - 1

#: RMW_DURATION_INFINITE as rmw reports it for unset deadline/lifespan/lease: {sec, nsec}.
INFINITE_DURATION = (9223372036, 854775807)

DEFAULT_CHUNK_SIZE = 768 * 1024  # mcap C++ (hence rosbag2) default chunk size


class BagError(RuntimeError):
    """Any bag problem, with a one-line message naming the file or type concerned."""


# --------------------------------------------------------------------------------------------
# Message definitions (rosbag2_cpp LocalMessageDefinitionSource, MSG format)
# --------------------------------------------------------------------------------------------

# Same regular expressions as local_message_definition_source.cpp (ECMAScript; ``^`` anchors the
# start of the text only, ``\s`` is ASCII whitespace).
_PACKAGE_TYPENAME_RE = re.compile(r'^([a-zA-Z0-9_]+)/(?:msg/|srv/)?([a-zA-Z0-9_]+)$', re.ASCII)
_MSG_FIELD_TYPE_RE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+', re.ASCII)
_PRIMITIVE_TYPES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string'))
_DELIMITER = '=' * 80 + '\n'
_MAX_RECURSION_DEPTH = 50


def _split_type(type_name: str) -> Tuple[str, str]:
    """'pkg/msg/Type' or 'pkg/Type' -> ('pkg', 'Type'); BagError otherwise.  Not in the paper."""
    m = _PACKAGE_TYPENAME_RE.match(type_name) if isinstance(type_name, str) else None
    if m is None or '/srv/' in type_name:
        raise BagError(f'message type {type_name!r}: not understood, expected pkg/msg/Type')
    return m.group(1), m.group(2)


def _normalise_type(type_name: str) -> str:
    """'sensor_msgs/JointState' -> 'sensor_msgs/msg/JointState'.  Not in the paper."""
    pkg, name = _split_type(type_name)
    return f'{pkg}/msg/{name}'


def _share_directory(package: str, type_name: str, prefix_path: str) -> str:
    """Share directory of ``package`` through the ament index (AMENT_PREFIX_PATH).

    Not in the paper.  Uses ament_index_python when importable, else the identical lookup
    (first prefix holding share/ament_index/resource_index/packages/<package>).
    """
    if not prefix_path:
        raise BagError(f'message type {type_name!r}: AMENT_PREFIX_PATH is not set, '
                       f'cannot find package {package!r}')
    try:
        from ament_index_python.packages import (
            PackageNotFoundError,
            get_package_share_directory,
        )
    except ImportError:  # pragma: no cover - ament_index_python ships with rclpy
        for prefix in prefix_path.split(os.pathsep):
            marker = os.path.join(prefix, 'share', 'ament_index', 'resource_index', 'packages',
                                  package)
            if prefix and os.path.isfile(marker):
                return os.path.join(prefix, 'share', package)
    else:
        try:
            return get_package_share_directory(package)
        except (PackageNotFoundError, ValueError, OSError):
            pass
    raise BagError(f'message type {type_name!r}: package {package!r} not found in the ament '
                   f'index (AMENT_PREFIX_PATH={prefix_path})')


def _load_msg(dep_name: str, root: str, prefix_path: str,
              cache: Dict[str, Tuple[str, List[str]]]) -> Tuple[str, List[str]]:
    """Text of ``<share>/msg/<Type>.msg`` and its sorted dependency names (std::set order)."""
    hit = cache.get(dep_name)
    if hit is not None:
        return hit
    pkg, name = _split_type(dep_name)
    path = os.path.join(_share_directory(pkg, root, prefix_path), 'msg', name + '.msg')
    try:
        with open(path, 'rb') as f:  # binary: no newline translation, like std::ifstream
            text = f.read().decode('utf-8', 'surrogateescape')
    except OSError:
        raise BagError(f'message type {root!r}: no definition {path} for {dep_name!r}') from None
    deps = set()
    for m in _MSG_FIELD_TYPE_RE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVE_TYPES:
            continue
        deps.add(t if '/' in t else f'{pkg}/{t}')
    hit = (text, sorted(deps))  # std::set<std::string>: byte-wise ascending
    cache[dep_name] = hit
    return hit


_definition_cache: Dict[Tuple[str, str], str] = {}


def message_definition(type_name: str) -> str:
    """Full ros2msg definition text of ``type_name`` exactly as rosbag2 stores it in the schema.

    Not in the paper.  Re-implements LocalMessageDefinitionSource::get_full_text (MSG format):
    the root .msg text verbatim, then depth-first for each not-yet-seen dependency (sorted, as
    named in the field declaration, unqualified names prefixed with the current package, no
    '/msg/'): ``"\\n" + "=" * 80 + "\\n" + "MSG: pkg/Type\\n" + its text``.  Each type appears once.
    Example: JointState.msg, then MSG: std_msgs/Header, then MSG: builtin_interfaces/Time.
    """
    prefix_path = os.environ.get('AMENT_PREFIX_PATH', '')
    key = (type_name, prefix_path)
    text = _definition_cache.get(key)
    if text is not None:
        return text
    _split_type(type_name)
    cache: Dict[str, Tuple[str, List[str]]] = {}
    seen = set()

    def append_recursive(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f'message type {type_name!r}: reached max recursion depth')
        spec_text, deps = _load_msg(name, type_name, prefix_path, cache)
        parts = [spec_text]
        for dep in deps:
            if dep not in seen:
                seen.add(dep)
                parts.append('\n')
                parts.append(_DELIMITER + 'MSG: ' + dep + '\n')
                parts.append(append_recursive(dep, depth - 1))
        return ''.join(parts)

    text = append_recursive(type_name, _MAX_RECURSION_DEPTH)
    _definition_cache[key] = text
    return text


_hash_cache: Dict[Tuple[str, str], str] = {}


def type_hash(type_name: str) -> str:
    """RIHS01 type hash of ``type_name`` (channel metadata ``topic_type_hash``).

    Not in the paper.  Read from the ``type_hashes`` list of the installed
    ``<share>/msg/<Type>.json`` type description (generated by rosidl; the same value the type
    support reports to the graph, which rosbag2 records).
    """
    prefix_path = os.environ.get('AMENT_PREFIX_PATH', '')
    full = _normalise_type(type_name)
    hit = _hash_cache.get((full, prefix_path))
    if hit is not None:
        return hit
    pkg, name = _split_type(full)
    path = os.path.join(_share_directory(pkg, type_name, prefix_path), 'msg', name + '.json')
    try:
        with open(path, 'rb') as f:
            hashes = json.load(f)['type_hashes']
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise BagError(f'message type {type_name!r}: no type hash in {path} ({e})') from None
    for entry in hashes:
        if entry.get('type_name') == full:
            hit = entry['hash_string']
            _hash_cache[(full, prefix_path)] = hit
            return hit
    raise BagError(f'message type {type_name!r}: {path} has no hash for {full}')


# --------------------------------------------------------------------------------------------
# QoS YAML (rosbag2_storage/src/rosbag2_storage/qos.cpp, metadata version 9)
# --------------------------------------------------------------------------------------------

# rmw enum value -> rmw_qos_*_policy_to_str() string (rosbag2 writes 'unknown' for UNKNOWN).
_HISTORY = {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'}
_RELIABILITY = {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
                4: 'best_available'}
_DURABILITY = {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
               4: 'best_available'}
_LIVELINESS = {0: 'system_default', 1: 'automatic', 3: 'manual_by_topic', 4: 'unknown',
               5: 'best_available'}


def _policy(key: str, value, table: Dict[int, str]) -> str:
    """Policy given as rmw string, rmw integer or rclpy enum -> rmw string.  Not in the paper."""
    if isinstance(value, str):
        s = value.strip().lower()
        if s.startswith(key + '_'):  # tolerate e.g. 'RELIABILITY_RELIABLE'
            s = s[len(key) + 1:]
        if s in table.values():
            return s
    else:
        try:
            s = table.get(operator.index(value))
        except TypeError:
            s = None
        if s is not None:
            return s
    raise ValueError(f'{key}: unknown policy {value!r} (one of {sorted(table.values())})')


def _duration(key: str, value) -> Tuple[int, int]:
    """(sec, nsec) tuple, integer nanoseconds or an object with ``.nanoseconds`` -> (sec, nsec)."""
    if hasattr(value, 'nanoseconds'):
        value = value.nanoseconds
    if isinstance(value, (tuple, list)) and len(value) == 2:
        try:
            sec, nsec = operator.index(value[0]), operator.index(value[1])
        except TypeError:
            raise ValueError(f'{key}: sec and nsec must be integers, got {value!r}') from None
    else:
        try:
            sec, nsec = divmod(operator.index(value), 1_000_000_000)
        except TypeError:
            raise ValueError(f'{key}: expected (sec, nsec) or integer nanoseconds, '
                             f'got {value!r}') from None
    if not (0 <= sec <= _U64_MAX and 0 <= nsec <= _U64_MAX):
        raise ValueError(f'{key}: out of range {value!r}')
    return sec, nsec


def _profile_fields(reliability='reliable', durability='volatile', history='keep_all', depth=0,
                    deadline=INFINITE_DURATION, lifespan=INFINITE_DURATION,
                    liveliness='automatic', liveliness_lease_duration=INFINITE_DURATION,
                    avoid_ros_namespace_conventions=False) -> str:
    """One profile as yaml-cpp emits it inside a block sequence (without the leading '- ')."""
    try:
        depth = operator.index(depth)
    except TypeError:
        raise ValueError(f'depth: expected an integer, got {depth!r}') from None
    if not 0 <= depth <= _U64_MAX:
        raise ValueError(f'depth: out of range {depth}')
    if not isinstance(avoid_ros_namespace_conventions, (bool, int)):
        raise ValueError('avoid_ros_namespace_conventions: expected a bool, '
                         f'got {avoid_ros_namespace_conventions!r}')
    lines = [
        f'history: {_policy("history", history, _HISTORY)}',
        f'  depth: {depth}',
        f'  reliability: {_policy("reliability", reliability, _RELIABILITY)}',
        f'  durability: {_policy("durability", durability, _DURABILITY)}',
    ]
    for key, value in (('deadline', deadline), ('lifespan', lifespan)):
        sec, nsec = _duration(key, value)
        lines += [f'  {key}:', f'    sec: {sec}', f'    nsec: {nsec}']
    lines.append(f'  liveliness: {_policy("liveliness", liveliness, _LIVELINESS)}')
    sec, nsec = _duration('liveliness_lease_duration', liveliness_lease_duration)
    lines += ['  liveliness_lease_duration:', f'    sec: {sec}', f'    nsec: {nsec}']
    lines.append('  avoid_ros_namespace_conventions: '
                 + ('true' if avoid_ros_namespace_conventions else 'false'))
    return '\n'.join(lines)


def offered_qos_profiles_yaml(reliability='reliable', durability='volatile', history='keep_all',
                              depth=0, deadline=INFINITE_DURATION, lifespan=INFINITE_DURATION,
                              liveliness='automatic',
                              liveliness_lease_duration=INFINITE_DURATION,
                              avoid_ros_namespace_conventions=False) -> str:
    """Channel metadata ``offered_qos_profiles`` for one offered profile, as rosbag2 Jazzy writes.

    Not in the paper.  ``serialize_rclcpp_qos_vector`` = ``YAML::Dump`` of a sequence of maps
    with keys history, depth, reliability, durability, deadline{sec,nsec}, lifespan{sec,nsec},
    liveliness, liveliness_lease_duration{sec,nsec}, avoid_ros_namespace_conventions, in that
    order; version 9 writes policies as rmw strings (``keep_all``, ``reliable``, ``volatile``,
    ``automatic``, ...); 2-space block indentation; no trailing newline.  Policies may be given
    as those strings, as rmw integers or as rclpy enums; durations as (sec, nsec), integer
    nanoseconds or an rclpy Duration.  Defaults for the durations are RMW_DURATION_INFINITE
    (what rmw reports for "not set").  Raises ValueError("<key>: <reason>").
    """
    return '- ' + _profile_fields(reliability, durability, history, depth, deadline, lifespan,
                                  liveliness, liveliness_lease_duration,
                                  avoid_ros_namespace_conventions)


def _profile_kwargs(profile) -> dict:
    """dict of offered_qos_profiles_yaml() keywords, or an rclpy QoSProfile -> keywords."""
    if isinstance(profile, dict):
        return profile
    kw = {}
    for key in ('reliability', 'durability', 'history', 'depth', 'deadline', 'lifespan',
                'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions'):
        if not hasattr(profile, key):
            raise ValueError(f'qos: {profile!r} has no attribute {key!r}')
        kw[key] = getattr(profile, key)
    return kw


def qos_profiles_yaml(profiles: Iterable) -> str:
    """``offered_qos_profiles`` for several offering publishers (rosbag2 stores one per endpoint).

    Not in the paper.  Each item is a dict of :func:`offered_qos_profiles_yaml` keywords or an
    rclpy QoSProfile (e.g. ``TopicEndpointInfo.qos_profile``).  An empty list gives ``[]``.
    """
    items = ['- ' + _profile_fields(**_profile_kwargs(p)) for p in profiles]
    return '\n'.join(items) if items else '[]'


def parse_offered_qos_profiles(text: str) -> List[dict]:
    """Inverse of :func:`qos_profiles_yaml` (accepts the version 8 integer form too).

    Not in the paper.  Returns dicts with rmw strings for the policies and (sec, nsec) tuples.
    """
    import yaml  # python3-yaml, a declared dependency; only needed for reading QoS back

    if not text:
        return []
    items = yaml.safe_load(text) or []
    tables = {'history': _HISTORY, 'reliability': _RELIABILITY, 'durability': _DURABILITY,
              'liveliness': _LIVELINESS}
    out = []
    for item in items:
        d = dict(item)
        for key, table in tables.items():
            if key in d:
                d[key] = _policy(key, d[key], table)
        for key in ('deadline', 'lifespan', 'liveliness_lease_duration'):
            if isinstance(d.get(key), dict):
                d[key] = (int(d[key]['sec']), int(d[key]['nsec']))
        out.append(d)
    return out


def _qos_to_yaml(qos) -> str:
    """add_topic's ``qos`` argument -> YAML string.  Not in the paper."""
    if qos is None:
        return offered_qos_profiles_yaml()
    if isinstance(qos, str):
        return qos
    if isinstance(qos, (list, tuple)):
        return qos_profiles_yaml(qos)
    return qos_profiles_yaml([qos])


# --------------------------------------------------------------------------------------------
# Writer
# --------------------------------------------------------------------------------------------

_MSG_HEADER = struct.Struct('<BQHIQQ')      # opcode, length, channel, sequence, log, publish
_MSG_INDEX_HEADER = struct.Struct('<BQHI')  # opcode, length, channel, records byte length
_CHUNK_HEADER = struct.Struct('<BQQQQI')    # opcode, length, start, end, uncompressed size, crc
_LITTLE = sys.byteorder == 'little'


def _record_bytes(record) -> bytes:
    """Serialise one mcap.records record (Header, Schema, Channel, ...).  Not in the paper."""
    rb = RecordBuilder()
    record.write(rb)
    return rb.end()


def _u64_array_bytes(values: array) -> bytes:
    """array('Q') -> little-endian bytes."""
    if not _LITTLE:  # pragma: no cover - all supported targets are little-endian
        values = array('Q', values)
        values.byteswap()
    return values.tobytes()


class _Chunk:
    """The chunk being filled: one (channel, sequence, log_time, cdr) tuple per message.

    Each write is a single list.append, so an exception raised by a signal handler at any
    bytecode boundary leaves the chunk consistent (the message is either in or out).
    """

    __slots__ = ('recs', 'size')

    def __init__(self) -> None:
        self.recs: list = []
        self.size = 0


class _ChunkEntry:
    """A chunk committed to the file: its ChunkIndex and per-channel message counts."""

    __slots__ = ('index', 'counts', 'start', 'end')

    def __init__(self, index: ChunkIndex, counts: Dict[int, int], start: int, end: int):
        self.index, self.counts, self.start, self.end = index, counts, start, end


class _Registry:
    """Immutable snapshot of schemas and channels; replaced by one assignment in add_topic."""

    __slots__ = ('chan_of', 'types', 'schemas', 'channels')

    def __init__(self, chan_of=None, types=None, schemas=None, channels=None):
        self.chan_of: Dict[str, int] = dict(chan_of or {})    # topic -> channel id
        self.types: Dict[str, str] = dict(types or {})        # topic -> type name
        self.schemas: Dict[str, Schema] = dict(schemas or {})  # type name -> Schema
        self.channels: Dict[int, Channel] = dict(channels or {})


class _Pending:
    """Roll-back information for a file append that may be interrupted by an exception.

    Exactly one of ``entry`` (chunk), ``reg`` (topic) or ``meta`` (metadata) is set: the object
    whose single assignment/append is the commit point of the operation.
    """

    __slots__ = ('fpos', 'chunk', 'entry', 'reg', 'meta')

    def __init__(self, fpos, chunk, entry=None, reg=None, meta=None):
        self.fpos, self.chunk, self.entry, self.reg, self.meta = fpos, chunk, entry, reg, meta


class BagWriter:
    """Chunked, indexed MCAP writer with the ROS 2 profile (rosbag2-compatible).

    Not in the paper (recording infrastructure).  Usage::

        with BagWriter('run.mcap') as bag:
            bag.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
            bag.write('/clock', stamp_ns, cdr_bytes)

    ``write`` stores ``log_time = publish_time = stamp_ns`` and a per-channel sequence number
    (1, 2, ...; uint32, wrapping).  Messages are buffered per chunk and a chunk (compressed
    ``zstd``/``lz4``/``none``, CRC-checked) is written with its Message Index records in one
    ``pwrite`` once its messages reach ``chunk_size`` bytes, on :meth:`flush` or on
    :meth:`close`.  ``close`` writes DataEnd, the summary (schemas, channels, Statistics, Chunk
    Indexes, Summary Offsets), the Footer and the closing magic.

    Safety: ``close()`` is idempotent and may be called from a signal handler, including one that
    interrupts ``write()`` on the same thread (the close then happens when that write returns).
    An exception raised inside any method (e.g. KeyboardInterrupt) never leaves a torn record:
    a half-done chunk write is truncated away and redone at the next flush/close.  Calls from
    several threads are serialised by a lock.  See the module docstring for what survives a kill.
    """

    def __init__(self, path, compression: Optional[str] = 'zstd',
                 chunk_size: int = DEFAULT_CHUNK_SIZE, *, compression_level: Optional[int] = None,
                 overwrite: bool = False, fsync: bool = False, library: str = LIBRARY):
        self.path = os.fspath(path)
        comp = (compression or 'none').lower()
        if comp in ('none', ''):
            self._compression, self._compress = '', None
        elif comp == 'zstd':
            import zstandard
            cctx = zstandard.ZstdCompressor(level=3 if compression_level is None
                                            else compression_level, write_content_size=True)
            self._compression, self._compress = 'zstd', cctx.compress
        elif comp == 'lz4':
            import lz4.frame
            level = 0 if compression_level is None else compression_level
            self._compression = 'lz4'
            self._compress = lambda data: lz4.frame.compress(data, compression_level=level)
        else:
            raise ValueError(f"compression: expected 'zstd', 'lz4' or 'none', got {compression!r}")
        try:
            chunk_size = operator.index(chunk_size)
        except TypeError:
            raise ValueError(f'chunk_size: expected an integer, got {chunk_size!r}') from None
        if chunk_size < 1:
            raise ValueError(f'chunk_size: must be >= 1, got {chunk_size}')
        self._chunk_size = chunk_size
        self._fsync = bool(fsync)
        flags = os.O_WRONLY | os.O_CREAT | getattr(os, 'O_CLOEXEC', 0)
        flags |= os.O_TRUNC if overwrite else os.O_EXCL
        try:
            self._fd: Optional[int] = os.open(self.path, flags, 0o644)
        except FileExistsError:
            raise BagError(f'{self.path}: already exists (pass overwrite=True to replace it)') \
                from None
        except OSError as e:
            raise BagError(f'{self.path}: cannot create ({e.strerror})') from None
        self._lock = threading.RLock()
        self._busy = False
        self._close_requested = False
        self._closed = False
        self._pending: Optional[_Pending] = None
        self._fpos = (0, 0)            # (file position, crc32 of everything written so far)
        self._reg = _Registry()
        self._seq: List[int] = [0]     # indexed by channel id
        self._chunk = _Chunk()
        self._done: List[_ChunkEntry] = []
        self._meta: Tuple[MetadataIndex, ...] = ()
        try:
            self._append(MCAP_MAGIC + _record_bytes(Header(profile='ros2', library=library)))
        except BaseException:
            if self._fd is not None:     # (a refused write has closed it already)
                os.close(self._fd)
            self._fd = None
            self._closed = True
            raise

    # -- context manager -------------------------------------------------------------------
    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        """True once the file is finalised (or closing failed); write() then raises BagError."""
        return self._closed

    # -- file appends with roll-back ---------------------------------------------------------
    def _append(self, blob: bytes) -> None:
        """pwrite ``blob`` at the current end; self._fpos moves only when all of it is written."""
        pos, crc = self._fpos
        view = memoryview(blob)
        off = pos
        try:
            while view:
                n = os.pwrite(self._fd, view, off)
                view = view[n:]
                off += n
            if self._fsync:
                os.fsync(self._fd)
        except OSError as e:
            self._fail_write(pos, e)
        self._fpos = (off, zlib.crc32(blob, crc))

    def _fail_write(self, pos: int, err: OSError) -> None:
        """A write the file system refused (disk full, I/O error): give up the file, cleanly.

        The partial record is cut off (ftruncate needs no space) so that the file ends after its
        last complete record, every chunk written before stays readable by a stream reader, and
        ``scripts/bag_recover.sh`` can finalise it; the writer is closed (later write() calls
        raise, close() does nothing) and the error names the file.
        """
        try:
            os.ftruncate(self._fd, pos)
        except OSError:
            pass
        fd, self._fd = self._fd, None
        self._closed = True
        self._pending = None
        try:
            os.close(fd)
        except OSError:
            pass
        raise BagError(f'{self.path}: write failed at byte {pos} ({err.strerror}); the file '
                       'keeps every chunk written before it (scripts/bag_recover.sh finalises '
                       'it)') from None

    def _recover(self) -> None:
        """Undo a file append that an exception interrupted (see _finish_chunk / add_topic)."""
        p = self._pending
        if p is None:
            return
        if p.entry is not None and self._done and self._done[-1] is p.entry:
            self._pending = None       # the chunk commit completed
            return
        if p.reg is not None and self._reg is p.reg:
            self._pending = None       # the topic registration completed
            return
        if p.meta is not None and self._meta is p.meta:
            self._pending = None       # the metadata record completed
            return
        os.ftruncate(self._fd, p.fpos[0])
        self._fpos = p.fpos
        if p.entry is not None and self._chunk is not p.chunk:
            # put the unwritten chunk back, followed by anything written since
            p.chunk.recs.extend(self._chunk.recs)
            p.chunk.size += self._chunk.size
            self._chunk = p.chunk
        self._pending = None

    # -- topics --------------------------------------------------------------------------------
    def add_topic(self, topic: str, type_name: str, qos=None, *,
                  topic_type_hash: Optional[str] = None) -> int:
        """Register ``topic`` of ``type_name``; returns its MCAP channel id.

        Not in the paper.  ``qos``: None (a reliable/volatile/keep_all profile), a YAML string
        from :func:`offered_qos_profiles_yaml`, a dict of its keywords, an rclpy QoSProfile, or
        a list of those (one per offering publisher).  Writes the Schema (once per type) and
        Channel records immediately.  Adding the same topic again with the same type returns
        the existing id.
        """
        if not isinstance(topic, str) or not topic:
            raise BagError(f'{self.path}: topic must be a non-empty string, got {topic!r}')
        full = _normalise_type(type_name)
        with self._lock:
            self._busy = True
            try:
                self._check_open()
                reg = self._reg
                if topic in reg.chan_of:
                    if reg.types[topic] != full:
                        raise BagError(f'{self.path}: topic {topic} already added with type '
                                       f'{reg.types[topic]}, not {full}')
                    return reg.chan_of[topic]
                metadata = {
                    'offered_qos_profiles': _qos_to_yaml(qos),
                    'topic_type_hash': (type_hash(full) if topic_type_hash is None
                                        else topic_type_hash),
                }
                new = _Registry(reg.chan_of, reg.types, reg.schemas, reg.channels)
                blob = b''
                schema = new.schemas.get(full)
                if schema is None:
                    schema = Schema(id=len(new.schemas) + 1, name=full, encoding='ros2msg',
                                    data=message_definition(full).encode('utf-8',
                                                                         'surrogateescape'))
                    new.schemas[full] = schema
                    blob += _record_bytes(schema)
                ch = len(new.channels) + 1
                if ch > 0xFFFF:
                    raise BagError(f'{self.path}: too many channels')
                channel = Channel(id=ch, topic=topic, message_encoding='cdr',
                                  schema_id=schema.id, metadata=metadata)
                new.channels[ch] = channel
                new.chan_of[topic] = ch
                new.types[topic] = full
                blob += _record_bytes(channel)
                while len(self._seq) <= ch:
                    self._seq.append(0)
                self._recover()
                self._pending = _Pending(self._fpos, self._chunk, reg=new)
                self._append(blob)
                self._reg = new          # commit point
                self._pending = None
                return ch
            finally:
                self._busy = False
                if self._close_requested:
                    self._close_locked()

    def topics(self) -> Dict[str, str]:
        """{topic: type name} of the registered topics."""
        return dict(self._reg.types)

    def add_metadata(self, name: str, data: Dict[str, str]) -> None:
        """Write an MCAP Metadata record ``name`` with string key/values (indexed in the summary).

        Not in the paper (run provenance: scenario, observer, ...).  Written immediately, outside
        chunks.  The name 'rosbag2' is reserved: rosbag2 parses that record as its own metadata.
        """
        if not isinstance(name, str) or not name:
            raise BagError(f'{self.path}: metadata name must be a non-empty string, got {name!r}')
        if name == 'rosbag2':
            raise BagError(f"{self.path}: metadata name 'rosbag2' is reserved for rosbag2")
        items = dict(data)
        for k, v in items.items():
            if not isinstance(k, str) or not isinstance(v, str):
                raise BagError(f'{self.path}: metadata {name!r}: key {k!r} and value {v!r} '
                               f'must both be strings')
        with self._lock:
            self._busy = True
            try:
                self._check_open()
                self._recover()
                blob = _record_bytes(Metadata(name=name, metadata=items))
                index = MetadataIndex(offset=self._fpos[0], length=len(blob), name=name)
                new = self._meta + (index,)
                self._pending = _Pending(self._fpos, self._chunk, meta=new)
                self._append(blob)
                self._meta = new         # commit point
                self._pending = None
            finally:
                self._busy = False
                if self._close_requested:
                    self._close_locked()

    # -- messages ------------------------------------------------------------------------------
    def write(self, topic: str, stamp_ns: int, cdr: bytes) -> None:
        """Append one CDR message; log_time = publish_time = ``stamp_ns`` (uint64 ns).

        Not in the paper.  O(1) and allocation-light: the message record is encoded when its
        chunk is finished.  Raises BagError for an unknown topic or after close().
        """
        with self._lock:
            self._busy = True
            try:
                if self._closed:
                    raise BagError(f'{self.path}: write() after close()')
                try:
                    ch = self._reg.chan_of[topic]
                except KeyError:
                    raise BagError(f'{self.path}: unknown topic {topic!r} '
                                   f'(call add_topic first)') from None
                stamp_ns = operator.index(stamp_ns)
                if not 0 <= stamp_ns <= _U64_MAX:
                    raise BagError(f'{self.path}: {topic}: stamp {stamp_ns} is not a uint64')
                if type(cdr) is not bytes:
                    cdr = bytes(cdr)  # own the payload: the caller may reuse its buffer
                seq = self._seq[ch] + 1
                if seq == 1 and cdr[:2] not in (b'\x00\x01', b'\x00\x00'):
                    # checked once per channel: catches a message object or a body without
                    # the 4-byte encapsulation header (00 01 00 00 = CDR little-endian)
                    raise BagError(f'{self.path}: {topic}: payload does not start with a CDR '
                                   f'encapsulation header (got {cdr[:4].hex()})')
                self._seq[ch] = seq
                chunk = self._chunk
                chunk.recs.append((ch, seq, stamp_ns, cdr))
                chunk.size += 31 + len(cdr)
                if chunk.size >= self._chunk_size:
                    self._finish_chunk()
            finally:
                self._busy = False
                if self._close_requested:
                    self._close_locked()

    def flush(self) -> None:
        """Write the chunk in progress now (bounds what a kill can lose).  Not in the paper."""
        with self._lock:
            self._busy = True
            try:
                if not self._closed:
                    self._finish_chunk()
            finally:
                self._busy = False
                if self._close_requested:
                    self._close_locked()

    def _encode_chunk(self, recs: list, chunk_start: int) -> Tuple[bytes, _ChunkEntry]:
        """Chunk record + Message Index records for ``recs`` at file offset ``chunk_start``."""
        pack = _MSG_HEADER.pack
        parts = []
        append = parts.append
        idx: Dict[int, array] = {}
        off = 0
        for ch, seq, t, data in recs:
            n = len(data)
            append(pack(5, 22 + n, ch, seq & 0xFFFFFFFF, t, t))
            append(data)
            a = idx.get(ch)
            if a is None:
                a = idx[ch] = array('Q')
            a.append(t)
            a.append(off)
            off += 31 + n
        raw = b''.join(parts)
        del parts
        start = min(r[2] for r in recs)
        end = max(r[2] for r in recs)
        comp = raw if self._compress is None else self._compress(raw)
        cname = self._compression.encode()
        body_len = 8 + 8 + 8 + 4 + 4 + len(cname) + 8 + len(comp)
        head = (_CHUNK_HEADER.pack(Opcode.CHUNK, body_len, start, end, len(raw), zlib.crc32(raw))
                + struct.pack('<I', len(cname)) + cname + struct.pack('<Q', len(comp)))
        chunk_len = len(head) + len(comp)
        blobs = [head, comp]
        offsets = {}
        index_len = 0
        counts = {}
        for ch in sorted(idx):
            a = idx[ch]
            offsets[ch] = chunk_start + chunk_len + index_len
            nbytes = 8 * len(a)
            blobs.append(_MSG_INDEX_HEADER.pack(Opcode.MESSAGE_INDEX, 6 + nbytes, ch, nbytes))
            blobs.append(_u64_array_bytes(a))
            index_len += 15 + nbytes
            counts[ch] = len(a) // 2
        index = ChunkIndex(message_start_time=start, message_end_time=end,
                           chunk_start_offset=chunk_start, chunk_length=chunk_len,
                           message_index_offsets=offsets, message_index_length=index_len,
                           compression=self._compression, compressed_size=len(comp),
                           uncompressed_size=len(raw))
        return b''.join(blobs), _ChunkEntry(index, counts, start, end)

    def _finish_chunk(self) -> None:
        """Write the chunk in progress (if any) and its message indexes in one pwrite."""
        self._recover()
        chunk = self._chunk
        if not chunk.recs:
            return
        blob, entry = self._encode_chunk(chunk.recs, self._fpos[0])
        self._pending = _Pending(self._fpos, chunk, entry=entry)
        self._chunk = _Chunk()
        self._append(blob)
        self._done.append(entry)       # commit point
        self._pending = None

    # -- close ---------------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f'{self.path}: writer is closed')

    def close(self) -> None:
        """Finalise the file (summary, chunk indexes, statistics, footer).  Idempotent.

        Not in the paper.  Safe from a signal handler: if the handler interrupted a write() on
        this thread, the close is deferred until that write() returns.
        """
        with self._lock:
            if self._busy:             # re-entered from a signal handler: finish after the op
                self._close_requested = True
                return
            self._close_locked()

    def _close_locked(self) -> None:
        if self._closed or self._fd is None:
            self._closed = True
            return
        self._busy = True
        try:
            self._finish_chunk()
            self._append(self._summary_blob())
            os.ftruncate(self._fd, self._fpos[0])
            if self._fsync:
                os.fsync(self._fd)
            fd, self._fd = self._fd, None
            self._closed = True
            os.close(fd)
        finally:
            self._busy = False
            self._close_requested = False

    def _summary_blob(self) -> bytes:
        """DataEnd + summary section + summary offsets + Footer + magic."""
        pos, data_crc = self._fpos
        data_end = _record_bytes(DataEnd(data_section_crc=data_crc))
        summary_start = pos + len(data_end)
        reg = self._reg
        counts: Dict[int, int] = {ch: 0 for ch in reg.channels}
        for e in self._done:
            for ch, n in e.counts.items():
                counts[ch] += n
        n_msgs = sum(counts.values())
        stats = Statistics(
            message_count=n_msgs,
            schema_count=len(reg.schemas),
            channel_count=len(reg.channels),
            attachment_count=0,
            metadata_count=len(self._meta),
            chunk_count=len(self._done),
            message_start_time=min((e.start for e in self._done), default=0),
            message_end_time=max((e.end for e in self._done), default=0),
            channel_message_counts=counts,
        )
        groups = [
            (Opcode.SCHEMA, [_record_bytes(s) for s in sorted(reg.schemas.values(),
                                                              key=lambda s: s.id)]),
            (Opcode.CHANNEL, [_record_bytes(reg.channels[ch]) for ch in sorted(reg.channels)]),
            (Opcode.STATISTICS, [_record_bytes(stats)]),
            (Opcode.CHUNK_INDEX, [_record_bytes(e.index) for e in self._done]),
            (Opcode.METADATA_INDEX, [_record_bytes(m) for m in self._meta]),
        ]
        summary = []
        offsets = []
        at = summary_start
        for opcode, recs in groups:
            if not recs:
                continue
            length = sum(len(r) for r in recs)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=at,
                                         group_length=length))
            summary.extend(recs)
            at += length
        summary_offset_start = at
        summary.extend(_record_bytes(o) for o in offsets)
        summary_bytes = b''.join(summary)
        crc = zlib.crc32(summary_bytes)
        crc = zlib.crc32(struct.pack('<BQQQ', Opcode.FOOTER, 20, summary_start,
                                     summary_offset_start), crc)
        footer = _record_bytes(Footer(summary_start=summary_start,
                                      summary_offset_start=summary_offset_start,
                                      summary_crc=crc))
        return data_end + summary_bytes + footer + MCAP_MAGIC

    def __del__(self) -> None:
        # a writer dropped without close() is still finalised (best effort; never raises)
        if not getattr(self, '_closed', True):
            try:
                self.close()
            except Exception:  # noqa: BLE001 - nothing sensible to do in a finaliser
                pass

    def __repr__(self) -> str:
        state = 'closed' if self._closed else 'open'
        return f'BagWriter({self.path!r}, {state}, {len(self._reg.channels)} topics)'


# --------------------------------------------------------------------------------------------
# Reader
# --------------------------------------------------------------------------------------------

_MSG_FIELDS = struct.Struct('<HIQQ')


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == '':
        return data
    if compression == 'zstd':
        import zstandard
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(data)
    raise ValueError(f'unsupported chunk compression {compression!r}')


def _parse_chunk_records(raw: bytes):
    """Records of an uncompressed chunk: ('m', ch, log_time, payload) / ('s', Schema) / ('c', ..)."""
    pos = 0
    n = len(raw)
    unpack_u64 = struct.Struct('<Q').unpack_from
    unpack_msg = _MSG_FIELDS.unpack_from
    while pos < n:
        if pos + 9 > n:
            raise ValueError('chunk data ends inside a record header')
        op = raw[pos]
        (length,) = unpack_u64(raw, pos + 1)
        body = pos + 9
        end = body + length
        if end > n:
            raise ValueError('record exceeds its chunk')
        if op == Opcode.MESSAGE:
            if length < 22:
                raise ValueError(f'message record too short ({length})')
            ch, _seq, log_time, _pub = unpack_msg(raw, body)
            yield ch, log_time, raw[body + 22:end]
        elif op == Opcode.SCHEMA:
            yield -1, 0, Schema.read(ReadDataStream(_BytesReader(raw[body:end])))
        elif op == Opcode.CHANNEL:
            yield -2, 0, Channel.read(ReadDataStream(_BytesReader(raw[body:end])))
        pos = end


class _BytesReader:
    """Minimal file-like over bytes for mcap.data_stream.ReadDataStream."""

    __slots__ = ('_b', '_p')

    def __init__(self, b: bytes):
        self._b, self._p = b, 0

    def read(self, n: int) -> bytes:
        d = self._b[self._p:self._p + n]
        self._p += len(d)
        return d


class BagReader:
    """Reader for ROS 2 MCAP bags (ours or rosbag2's).  Not in the paper.

    ``topics()`` -> {topic: type}, ``counts()`` -> {topic: n} from the summary Statistics,
    ``messages(topics=None)`` -> (topic, type_name, log_time_ns, cdr) in log-time order (ties
    in file order, like mcap's reader).  Validates the ``ros2`` profile and the ``ros2msg`` /
    ``cdr`` encodings.  Problems raise :class:`BagError` naming the path.

    A file without footer (writer killed or still running) raises BagError unless
    ``allow_truncated=True``: the file is then read sequentially with mcap's non-seeking
    StreamReader and every message of every complete chunk is returned (messages sorted by log
    time within each chunk, chunks in file order); ``truncated`` is True and ``stop_reason``
    says where and why reading stopped.  A complete file without a summary is read the same way.
    """

    def __init__(self, path, *, allow_truncated: bool = False, validate_crcs: bool = True):
        self.path = os.fspath(path)
        self.truncated = False
        self.stop_reason: Optional[str] = None
        self._validate_crcs = validate_crcs
        try:
            self._f = open(self.path, 'rb')
        except FileNotFoundError:
            raise BagError(f'{self.path}: no such file') from None
        except IsADirectoryError:
            raise BagError(f'{self.path}: is a directory, expected an .mcap file') from None
        except OSError as e:
            raise BagError(f'{self.path}: cannot open ({e.strerror})') from None
        try:
            self._open(allow_truncated)
        except BaseException:
            self._f.close()
            raise

    def _fail(self, problem: str) -> BagError:
        return BagError(f'{self.path}: {problem}')

    def _open(self, allow_truncated: bool) -> None:
        f = self._f
        size = os.fstat(f.fileno()).st_size
        if size == 0:
            raise self._fail('empty file, not an MCAP bag')
        if f.read(8) != MCAP_MAGIC:
            raise self._fail('not an MCAP file (bad magic)')
        try:
            header = next(StreamReader(f, skip_magic=True).records)
        except Exception as e:
            raise self._fail(f'not an MCAP file or truncated before its header ({e})') from None
        if not isinstance(header, Header):
            raise self._fail(f'first record is {type(header).__name__}, not a Header')
        if header.profile != 'ros2':
            raise self._fail(f'MCAP profile is {header.profile!r}, expected \'ros2\'')
        self.library = header.library
        self._schemas: Dict[int, Schema] = {}
        self._channels: Dict[int, Channel] = {}
        self._chunk_indexes: List[ChunkIndex] = []
        self._stats: Optional[Statistics] = None
        self._stream_counts: Optional[Dict[int, int]] = None
        self._metadata_indexes: List[MetadataIndex] = []
        self._stream_metadata: List[Metadata] = []
        footer = None
        tail = 8 + 29 + 8  # footer record (9 + 20) + magic, after at least the leading magic
        if size >= 8 + tail:
            f.seek(size - 8)
            if f.read(8) == MCAP_MAGIC:
                f.seek(size - 8 - 29)
                try:
                    footer = next(StreamReader(f, skip_magic=True).records)
                except Exception:
                    footer = None
                if not isinstance(footer, Footer):
                    footer = None
        if footer is None:
            if not allow_truncated:
                raise self._fail('truncated MCAP (no footer: the writer was killed or is still '
                                 'writing); open with allow_truncated=True to read its complete '
                                 'chunks')
            self.truncated = True
            self._stream = True
        elif footer.summary_start == 0:
            self._stream = True        # valid but unindexed: read sequentially
        else:
            self._stream = False
            self._read_summary(footer, size)
        if self._stream:
            self._scan_definitions()
        self._validate()

    def _read_summary(self, footer: Footer, size: int) -> None:
        f = self._f
        if not 8 < footer.summary_start < size:
            raise self._fail(f'corrupt footer (summary offset {footer.summary_start})')
        f.seek(footer.summary_start)
        try:
            for rec in StreamReader(f, skip_magic=True).records:
                if isinstance(rec, Schema):
                    self._schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    self._channels[rec.id] = rec
                elif isinstance(rec, ChunkIndex):
                    self._chunk_indexes.append(rec)
                elif isinstance(rec, Statistics):
                    self._stats = rec
                elif isinstance(rec, MetadataIndex):
                    self._metadata_indexes.append(rec)
                elif isinstance(rec, Footer):
                    break
        except Exception as e:
            raise self._fail(f'corrupt summary section ({e})') from None
        for ch in self._channels.values():
            if ch.schema_id not in self._schemas:
                raise self._fail(f'channel {ch.topic!r} refers to missing schema {ch.schema_id}')

    def _validate(self) -> None:
        for ch in self._channels.values():
            if ch.message_encoding != 'cdr':
                raise self._fail(f'topic {ch.topic!r} has message encoding '
                                 f'{ch.message_encoding!r}, expected \'cdr\'')
            schema = self._schemas.get(ch.schema_id)
            if schema is None or schema.encoding != 'ros2msg':
                enc = None if schema is None else schema.encoding
                raise self._fail(f'topic {ch.topic!r} has schema encoding {enc!r}, '
                                 f'expected \'ros2msg\'')

    # -- sequential (non-seeking) reading ------------------------------------------------------
    def _stream_records(self, collect_metadata: bool = False):
        """Data-section records via mcap's StreamReader, stopping quietly at a cut/corrupt tail.

        Yields ('m', ch, log_time, payload) for messages and keeps schemas/channels up to date.
        Complete chunks only: StreamReader raises before yielding a record cut by end of file.
        """
        f = self._f
        f.seek(0)
        reader = StreamReader(f, skip_magic=False, emit_chunks=True)
        records = reader.records
        while True:
            at = f.tell()
            try:
                rec = next(records)
            except StopIteration:
                return
            except Exception as e:
                self.stop_reason = f'stopped near byte {at}: {type(e).__name__}: {e}'
                return
            if isinstance(rec, Chunk):
                try:
                    raw = _decompress(rec.compression, rec.data, rec.uncompressed_size)
                    if (self._validate_crcs and rec.uncompressed_crc
                            and zlib.crc32(raw) != rec.uncompressed_crc):
                        raise ValueError('chunk CRC mismatch')
                    items = list(_parse_chunk_records(raw))
                except Exception as e:
                    self.stop_reason = f'bad chunk near byte {at}: {e}'
                    return
                msgs = []
                for ch, t, obj in items:
                    if ch == -1:
                        self._schemas.setdefault(obj.id, obj)
                    elif ch == -2:
                        self._add_stream_channel(obj)
                    else:
                        msgs.append((t, ch, obj))
                msgs.sort(key=_first)
                for t, ch, data in msgs:
                    yield ch, t, data
            elif isinstance(rec, Schema):
                self._schemas.setdefault(rec.id, rec)
            elif isinstance(rec, Channel):
                self._add_stream_channel(rec)
            elif isinstance(rec, Message):
                yield rec.channel_id, rec.log_time, rec.data
            elif isinstance(rec, Metadata) and collect_metadata:
                self._stream_metadata.append(rec)
            elif isinstance(rec, (DataEnd, Footer)):
                return

    def _add_stream_channel(self, rec: Channel) -> None:
        if rec.id not in self._channels:
            self._channels[rec.id] = rec
            self._validate()

    def _scan_definitions(self) -> None:
        """Stream mode: one pass for schemas, channels and per-channel counts."""
        counts: Dict[int, int] = {}
        for ch, _t, _d in self._stream_records(collect_metadata=True):
            counts[ch] = counts.get(ch, 0) + 1
        self._stream_counts = counts
        for ch in counts:
            if ch not in self._channels:
                raise self._fail(f'message on undeclared channel {ch}')

    # -- public API ----------------------------------------------------------------------------
    def topics(self) -> Dict[str, str]:
        """{topic: type name (e.g. 'sensor_msgs/msg/JointState')}."""
        return {c.topic: self._schemas[c.schema_id].name
                for c in sorted(self._channels.values(), key=lambda c: c.id)}

    def counts(self) -> Dict[str, int]:
        """{topic: message count} from the Statistics record (stream mode: counted)."""
        if self._stream_counts is not None:
            per_ch = self._stream_counts
        elif self._stats is not None:
            per_ch = self._stats.channel_message_counts
        else:
            per_ch = {}
            for ci in self._chunk_indexes:
                for ch, _t, _d in self._chunk_messages(ci, None):
                    per_ch[ch] = per_ch.get(ch, 0) + 1
        out = {c.topic: 0 for c in sorted(self._channels.values(), key=lambda c: c.id)}
        for ch, n in per_ch.items():
            if ch in self._channels:
                out[self._channels[ch].topic] += n
        return out

    @property
    def message_count(self) -> int:
        return sum(self.counts().values())

    def definition(self, topic: str) -> str:
        """Schema text (message definition) stored for ``topic``."""
        return self._schemas[self._channel_of(topic).schema_id].data.decode('utf-8',
                                                                           'surrogateescape')

    def metadata(self) -> Dict[str, Dict[str, str]]:
        """{name: {key: value}} of the file's Metadata records (a later record of the same
        name replaces an earlier one)."""
        if self._stream:
            recs = self._stream_metadata
        else:
            recs = []
            for mi in self._metadata_indexes:
                self._f.seek(mi.offset)
                rec = self._f.read(mi.length)
                try:
                    if len(rec) != mi.length or rec[0] != Opcode.METADATA:
                        raise ValueError('no metadata record at the indexed offset')
                    recs.append(Metadata.read(ReadDataStream(_BytesReader(rec[9:]))))
                except Exception as e:
                    raise self._fail(f'corrupt metadata record at byte {mi.offset} ({e})') \
                        from None
        return {m.name: dict(m.metadata) for m in recs}

    def channel_metadata(self, topic: str) -> Dict[str, str]:
        """Channel metadata of ``topic`` (offered_qos_profiles, topic_type_hash)."""
        return dict(self._channel_of(topic).metadata)

    def qos(self, topic: str) -> List[dict]:
        """Recorded offered QoS profiles of ``topic`` (see parse_offered_qos_profiles)."""
        return parse_offered_qos_profiles(self.channel_metadata(topic).get(
            'offered_qos_profiles', ''))

    def _channel_of(self, topic: str) -> Channel:
        for c in self._channels.values():
            if c.topic == topic:
                return c
        raise BagError(f'{self.path}: no topic {topic!r}')

    def _chunk_messages(self, ci: ChunkIndex, wanted: Optional[set]) -> List[tuple]:
        """(channel, log_time, payload) of one chunk, sorted by log time (stable)."""
        f = self._f
        f.seek(ci.chunk_start_offset)
        rec = f.read(ci.chunk_length)
        try:
            if len(rec) != ci.chunk_length or rec[0] != Opcode.CHUNK:
                raise ValueError('no chunk record at the indexed offset')
            _op, _len, _s, _e, usize, crc = _CHUNK_HEADER.unpack_from(rec, 0)
            (clen,) = struct.unpack_from('<I', rec, 37)
            cname = rec[41:41 + clen].decode()
            (dlen,) = struct.unpack_from('<Q', rec, 41 + clen)
            data = rec[49 + clen:49 + clen + dlen]
            if len(data) != dlen:
                raise ValueError('chunk data shorter than declared')
            raw = _decompress(cname, data, usize)
            if len(raw) != usize:
                raise ValueError('chunk size mismatch')
            if self._validate_crcs and crc and zlib.crc32(raw) != crc:
                raise ValueError('chunk CRC mismatch')
            out = [(t, ch, d) for ch, t, d in _parse_chunk_records(raw)
                   if ch >= 0 and (wanted is None or ch in wanted)]
        except Exception as e:
            raise self._fail(f'corrupt chunk at byte {ci.chunk_start_offset} ({e})') from None
        out.sort(key=_first)
        return [(ch, t, d) for t, ch, d in out]

    def messages(self, topics: Optional[Iterable[str]] = None
                 ) -> Iterator[Tuple[str, str, int, bytes]]:
        """Yield (topic, type_name, log_time_ns, cdr_bytes) in log-time order.

        Not in the paper.  ``topics``: an iterable of topic names (or one name) to keep.
        """
        if isinstance(topics, str):
            topics = [topics]
        wanted = None
        if topics is not None:
            names = set(topics)
            wanted = {c.id for c in self._channels.values() if c.topic in names}
        info = {c.id: (c.topic, self._schemas[c.schema_id].name)
                for c in self._channels.values()}
        if self._stream:
            for ch, t, data in self._stream_records():
                if wanted is None or ch in wanted:
                    topic, type_name = info.get(ch) or self._late_info(ch, info)
                    yield topic, type_name, t, data
            return
        chunks = [ci for ci in self._chunk_indexes
                  if wanted is None or not ci.message_index_offsets
                  or any(ch in wanted for ch in ci.message_index_offsets)]
        # Same order as mcap's SeekingReader: key (log_time, chunk offset, index in chunk); a
        # chunk enters the heap with key (start_time, chunk offset, -1) and is decompressed only
        # when it reaches the top, so memory holds just the chunks that overlap in time.
        heap = [((ci.message_start_time, ci.chunk_start_offset, -1), ci, None) for ci in chunks]
        heapq.heapify(heap)
        while heap:
            _key, ci, state = heapq.heappop(heap)
            if state is None:
                msgs = self._chunk_messages(ci, wanted)
                if msgs:
                    heapq.heappush(heap, ((msgs[0][1], ci.chunk_start_offset, 0), ci, msgs))
                continue
            off = ci.chunk_start_offset
            i = _key[2]
            n = len(state)
            limit = heap[0][0] if heap else None
            lt = limit[0] if limit is not None else None
            while i < n:
                ch, t, data = state[i]
                if lt is not None and t >= lt and (t, off, i) > limit:
                    heapq.heappush(heap, ((t, off, i), ci, state))
                    break
                topic, type_name = info[ch]
                yield topic, type_name, t, data
                i += 1

    def _late_info(self, ch: int, info: dict) -> Tuple[str, str]:
        c = self._channels.get(ch)
        if c is None:
            raise self._fail(f'message on undeclared channel {ch}')
        info[ch] = (c.topic, self._schemas[c.schema_id].name)
        return info[ch]

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> 'BagReader':
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _first(item):
    return item[0]
