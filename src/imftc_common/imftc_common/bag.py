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

Differences from rosbag2, on purpose: chunks are zstd-compressed (level 3) and carry CRCs (rosbag2
defaults to uncompressed chunks without CRC), the data section CRC is written, and each channel's
messages get a sequence number 1, 2, 3, ... (rosbag2 writes 0).

Only what the project uses is here (issue 11): the writer of the recorder, the simulator and the
tools (``BagWriter(path, overwrite=True)``, one QoS profile, zstd) with its disk-full behaviour,
and the reader of the report, replayer, bag_recover and reobserve. Why the writer and the reader
are home-made instead of ``mcap.writer.Writer`` / ``mcap.reader.make_reader``: measured speed
(docs/performance.md, ``scripts/bench_bag.sh``) and, for the writer, the bytes of every bag.

Payloads are complete CDR byte strings (4-byte encapsulation header ``00 01 00 00`` and a
little-endian XCDR1 body); this module never serialises.  Beware:
``rclpy.serialization.serialize_message`` returns a buffer with uninitialised padding bytes and,
for some messages, 8 extra trailing bytes (a JointState with empty velocity/effort: 76 bytes for a
68-byte CDR); strict readers such as ``rosbags`` reject those payloads.

Crash behaviour of :class:`BagWriter`: the Header, Schema and Channel records are written to the
file as soon as a topic is added, and every finished chunk is written together with its Message
Index records in one ``pwrite``; the chunk being filled lives in memory only.  A writer that is
killed (SIGKILL, OOM, power cut) therefore leaves a file without summary or
footer whose complete chunks are all readable by a non-seeking reader
(``mcap.stream_reader.StreamReader``, ``mcap.reader.NonSeekingReader`` until it reaches the cut, or
``BagReader(path, allow_truncated=True)``); lost are the messages of the chunk in progress (at most
``chunk_size`` bytes) and any chunk whose write was cut.
Seeking readers (rosbag2, ``rosbags``, ``mcap.reader.SeekingReader``) need the footer and refuse
such a file; rewrite it with :class:`BagReader` + :class:`BagWriter` to repair it.
"""

from __future__ import annotations

import heapq
import json
import os
import re
import struct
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

from imftc_common.contract import QOS_SETTINGS

__all__ = [
    'BagError',
    'BagReader',
    'BagWriter',
    'INFINITE_DURATION',
    'message_definition',
    'offered_qos_profiles_yaml',
    'type_hash',
]

_PROJECT_VERSION = '0.1.0'
LIBRARY = f'imftc/{_PROJECT_VERSION} (imftc_common.bag; mcap-python/{mcap.__version__})'

MCAP_MAGIC = b'\x89MCAP0\r\n'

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

def offered_qos_profiles_yaml(settings=None) -> str:
    """Channel metadata ``offered_qos_profiles`` of the contract's one profile, as rosbag2 Jazzy
    writes it.

    Not in the paper.  ``serialize_rclcpp_qos_vector`` = ``YAML::Dump`` of a sequence of maps
    with keys history, depth, reliability, durability, deadline{sec,nsec}, lifespan{sec,nsec},
    liveliness, liveliness_lease_duration{sec,nsec}, avoid_ros_namespace_conventions, in that
    order; version 9 writes policies as rmw strings; 2-space block indentation; no trailing
    newline.  Unset durations are RMW_DURATION_INFINITE (what rmw reports for "not set").
    ``settings``: contract.QOS_SETTINGS (the default).
    """
    q = QOS_SETTINGS if settings is None else settings
    sec, nsec = INFINITE_DURATION
    inf = f'\n    sec: {sec}\n    nsec: {nsec}'
    return (f"- history: {q['history']}\n  depth: {q['depth']}\n"
            f"  reliability: {q['reliability']}\n  durability: {q['durability']}\n"
            f'  deadline:{inf}\n  lifespan:{inf}\n  liveliness: automatic\n'
            f'  liveliness_lease_duration:{inf}\n  avoid_ros_namespace_conventions: false')


# --------------------------------------------------------------------------------------------
# Writer
# --------------------------------------------------------------------------------------------

_MSG_HEADER = struct.Struct('<BQHIQQ')      # opcode, length, channel, sequence, log, publish
_MSG_INDEX_HEADER = struct.Struct('<BQHI')  # opcode, length, channel, records byte length
_CHUNK_HEADER = struct.Struct('<BQQQQI')    # opcode, length, start, end, uncompressed size, crc


def _record_bytes(record) -> bytes:
    """Serialise one mcap.records record (Header, Schema, Channel, ...).  Not in the paper."""
    rb = RecordBuilder()
    record.write(rb)
    return rb.end()


class _ChunkEntry:
    """A chunk committed to the file: its ChunkIndex and per-channel message counts."""

    __slots__ = ('index', 'counts', 'start', 'end')

    def __init__(self, index: ChunkIndex, counts: Dict[int, int], start: int, end: int):
        self.index, self.counts, self.start, self.end = index, counts, start, end


class BagWriter:
    """Chunked, indexed MCAP writer with the ROS 2 profile (rosbag2-compatible).

    Not in the paper (recording infrastructure).  Usage::

        with BagWriter('run.mcap', overwrite=True) as bag:
            bag.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
            bag.write('/clock', stamp_ns, cdr_bytes)

    ``write`` stores ``log_time = publish_time = stamp_ns`` and a per-channel sequence number
    (1, 2, ...; uint32, wrapping).  Messages are buffered per chunk and a chunk (zstd,
    CRC-checked) is written with its Message Index records in one ``pwrite`` once its messages
    reach ``chunk_size`` bytes or on :meth:`close`, which then writes DataEnd, the summary
    (schemas, channels, Statistics, Chunk Indexes, Metadata Indexes, Summary Offsets), the Footer
    and the closing magic.  ``close()`` is idempotent.  A write the file system refuses (disk
    full) leaves the file ending after its last complete record and raises BagError (see
    _fail_write).  See the module docstring for what survives a kill.
    """

    def __init__(self, path, *, overwrite: bool = False, chunk_size: int = DEFAULT_CHUNK_SIZE):
        self.path = os.fspath(path)
        import zstandard
        self._compress = zstandard.ZstdCompressor(level=3, write_content_size=True).compress
        self._chunk_size = int(chunk_size)
        flags = os.O_WRONLY | os.O_CREAT | getattr(os, 'O_CLOEXEC', 0)
        flags |= os.O_TRUNC if overwrite else os.O_EXCL
        try:
            self._fd: Optional[int] = os.open(self.path, flags, 0o644)
        except FileExistsError:
            raise BagError(f'{self.path}: already exists (pass overwrite=True to replace it)') \
                from None
        except OSError as e:
            raise BagError(f'{self.path}: cannot create ({e.strerror})') from None
        self._closed = False
        self._fpos = (0, 0)            # (file position, crc32 of everything written so far)
        self._chan_of: Dict[str, int] = {}        # topic -> channel id
        self._types: Dict[str, str] = {}          # topic -> type name
        self._schemas: Dict[str, Schema] = {}     # type name -> Schema
        self._channels: Dict[int, Channel] = {}
        self._seq: List[int] = [0]     # indexed by channel id
        self._recs: list = []          # the chunk being filled: (channel, seq, log_time, cdr)
        self._size = 0
        self._done: List[_ChunkEntry] = []
        self._meta: List[MetadataIndex] = []
        try:
            self._append(MCAP_MAGIC + _record_bytes(Header(profile='ros2', library=LIBRARY)))
        except BaseException:
            if self._fd is not None:     # (a refused write has closed it already)
                os.close(self._fd)
            self._fd = None
            self._closed = True
            raise

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        """True once the file is finalised (or a write failed); write() then raises BagError."""
        return self._closed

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
        try:
            os.close(fd)
        except OSError:
            pass
        raise BagError(f'{self.path}: write failed at byte {pos} ({err.strerror}); the file '
                       'keeps every chunk written before it (scripts/bag_recover.sh finalises '
                       'it)') from None

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f'{self.path}: writer is closed')

    def add_topic(self, topic: str, type_name: str) -> int:
        """Register ``topic`` of ``type_name`` (contract QoS); returns its MCAP channel id.

        Not in the paper.  Writes the Schema (once per type) and Channel records immediately.
        Adding the same topic again with the same type returns the existing id.
        """
        self._check_open()
        if not isinstance(topic, str) or not topic:
            raise BagError(f'{self.path}: topic must be a non-empty string, got {topic!r}')
        full = _normalise_type(type_name)
        if topic in self._chan_of:
            if self._types[topic] != full:
                raise BagError(f'{self.path}: topic {topic} already added with type '
                               f'{self._types[topic]}, not {full}')
            return self._chan_of[topic]
        metadata = {'offered_qos_profiles': offered_qos_profiles_yaml(),
                    'topic_type_hash': type_hash(full)}
        blob = b''
        schema = self._schemas.get(full)
        if schema is None:
            schema = Schema(id=len(self._schemas) + 1, name=full, encoding='ros2msg',
                            data=message_definition(full).encode('utf-8', 'surrogateescape'))
            blob += _record_bytes(schema)
        ch = len(self._channels) + 1
        channel = Channel(id=ch, topic=topic, message_encoding='cdr', schema_id=schema.id,
                          metadata=metadata)
        self._append(blob + _record_bytes(channel))
        self._schemas[full] = schema
        self._channels[ch] = channel
        self._chan_of[topic] = ch
        self._types[topic] = full
        self._seq.append(0)
        return ch

    def topics(self) -> Dict[str, str]:
        """{topic: type name} of the registered topics."""
        return dict(self._types)

    def add_metadata(self, name: str, data: Dict[str, str]) -> None:
        """Write an MCAP Metadata record ``name`` with string key/values (indexed in the summary).

        Not in the paper (run provenance: the scenario).  Written immediately, outside chunks.
        """
        self._check_open()
        items = dict(data)
        for k, v in items.items():
            if not isinstance(k, str) or not isinstance(v, str):
                raise BagError(f'{self.path}: metadata {name!r}: key {k!r} and value {v!r} '
                               f'must both be strings')
        blob = _record_bytes(Metadata(name=name, metadata=items))
        index = MetadataIndex(offset=self._fpos[0], length=len(blob), name=name)
        self._append(blob)
        self._meta.append(index)

    def write(self, topic: str, stamp_ns: int, cdr: bytes) -> None:
        """Append one CDR message; log_time = publish_time = ``stamp_ns`` (uint64 ns).

        Not in the paper.  O(1) and allocation-light: the message record is encoded when its
        chunk is finished.  Raises BagError for an unknown topic or after close().
        """
        if self._closed:
            raise BagError(f'{self.path}: write() after close()')
        try:
            ch = self._chan_of[topic]
        except KeyError:
            raise BagError(f'{self.path}: unknown topic {topic!r} (call add_topic first)') \
                from None
        if type(cdr) is not bytes:
            cdr = bytes(cdr)  # own the payload: the caller may reuse its buffer
        seq = self._seq[ch] + 1
        if seq == 1 and cdr[:2] not in (b'\x00\x01', b'\x00\x00'):
            # checked once per channel: catches a message object or a body without the 4-byte
            # encapsulation header (00 01 00 00 = CDR little-endian)
            raise BagError(f'{self.path}: {topic}: payload does not start with a CDR '
                           f'encapsulation header (got {cdr[:4].hex()})')
        self._seq[ch] = seq
        self._recs.append((ch, seq, stamp_ns, cdr))
        self._size += 31 + len(cdr)
        if self._size >= self._chunk_size:
            self._finish_chunk()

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
        comp = self._compress(raw)
        cname = b'zstd'
        body_len = 8 + 8 + 8 + 4 + 4 + len(cname) + 8 + len(comp)
        head = (_CHUNK_HEADER.pack(Opcode.CHUNK, body_len, start, end, len(raw), zlib.crc32(raw))
                + struct.pack('<I', len(cname)) + cname + struct.pack('<Q', len(comp)))
        chunk_len = len(head) + len(comp)
        blobs = [head, comp]
        offsets = {}
        index_len = 0
        counts = {}
        for ch in sorted(idx):
            a = idx[ch]     # array('Q'): native order, little-endian on every target here
            offsets[ch] = chunk_start + chunk_len + index_len
            nbytes = 8 * len(a)
            blobs.append(_MSG_INDEX_HEADER.pack(Opcode.MESSAGE_INDEX, 6 + nbytes, ch, nbytes))
            blobs.append(a.tobytes())
            index_len += 15 + nbytes
            counts[ch] = len(a) // 2
        index = ChunkIndex(message_start_time=start, message_end_time=end,
                           chunk_start_offset=chunk_start, chunk_length=chunk_len,
                           message_index_offsets=offsets, message_index_length=index_len,
                           compression='zstd', compressed_size=len(comp),
                           uncompressed_size=len(raw))
        return b''.join(blobs), _ChunkEntry(index, counts, start, end)

    def _finish_chunk(self) -> None:
        """Write the chunk in progress (if any) and its message indexes in one pwrite. The
        chunk leaves memory exactly when the file position has moved past it: a
        KeyboardInterrupt before the write loses nothing (close() writes it again at the same
        place), one just after it does not make close() write it a second time."""
        if not self._recs:
            return
        pos = self._fpos[0]
        blob, entry = self._encode_chunk(self._recs, pos)
        try:
            self._append(blob)
        finally:
            if self._fpos[0] != pos:
                self._done.append(entry)
                self._recs, self._size = [], 0

    def close(self) -> None:
        """Finalise the file (summary, chunk indexes, statistics, footer).  Idempotent."""
        if self._closed or self._fd is None:
            self._closed = True
            return
        self._finish_chunk()
        self._append(self._summary_blob())
        os.ftruncate(self._fd, self._fpos[0])
        fd, self._fd = self._fd, None
        self._closed = True
        os.close(fd)

    def _summary_blob(self) -> bytes:
        """DataEnd + summary section + summary offsets + Footer + magic."""
        pos, data_crc = self._fpos
        data_end = _record_bytes(DataEnd(data_section_crc=data_crc))
        summary_start = pos + len(data_end)
        counts: Dict[int, int] = {ch: 0 for ch in self._channels}
        for e in self._done:
            for ch, n in e.counts.items():
                counts[ch] += n
        n_msgs = sum(counts.values())
        stats = Statistics(
            message_count=n_msgs,
            schema_count=len(self._schemas),
            channel_count=len(self._channels),
            attachment_count=0,
            metadata_count=len(self._meta),
            chunk_count=len(self._done),
            message_start_time=min((e.start for e in self._done), default=0),
            message_end_time=max((e.end for e in self._done), default=0),
            channel_message_counts=counts,
        )
        groups = [
            (Opcode.SCHEMA, [_record_bytes(s) for s in sorted(self._schemas.values(),
                                                              key=lambda s: s.id)]),
            (Opcode.CHANNEL, [_record_bytes(self._channels[ch]) for ch in sorted(self._channels)]),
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

    def __repr__(self) -> str:
        state = 'closed' if self._closed else 'open'
        return f'BagWriter({self.path!r}, {state}, {len(self._channels)} topics)'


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

    def __init__(self, path, *, allow_truncated: bool = False):
        self.path = os.fspath(path)
        self.truncated = False
        self.stop_reason: Optional[str] = None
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
                    if rec.uncompressed_crc and zlib.crc32(raw) != rec.uncompressed_crc:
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
            if crc and zlib.crc32(raw) != crc:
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
