"""MCAP bags in the rosbag2 layout: the one place that writes and reads them.

Writing (:class:`BagWriter`) follows what rosbag2 Jazzy's ``rosbag2_storage_mcap`` writes, so
Foxglove and ``ros2 bag`` read our bags:

* header profile ``ros2``; one schema per type, encoding ``ros2msg``, name ``pkg/msg/Type``, data
  = the complete message definition (:func:`schema_text`, the algorithm of rosbag2_cpp's
  ``LocalMessageDefinitionSource::get_full_text``);
* one channel per topic, message encoding ``cdr``, metadata ``offered_qos_profiles`` (the YAML of
  :func:`qos_profiles_yaml`, rosbag2_storage ``qos.cpp``, metadata version 9: policy names as
  strings, durations as ``{sec, nsec}``) and ``topic_type_hash``;
* at close, a metadata record ``rosbag2`` with key ``serialized_metadata``: the YAML of the bag
  information as ``MCAPStorage::update_metadata`` writes it (the ``BagMetadata`` map itself, not
  wrapped in ``rosbag2_bagfile_information:``).

Reading (:func:`open_bag`, :func:`iter_messages`) streams chunk by chunk (memory flat in the bag
size) with its own record parser, which is faster than ``mcap.reader`` because it builds no record
objects for messages. A file without summary and footer (a recorder killed mid-run) is read up to
its last complete chunk and marked ``recovered``.

Nothing here imports rclpy: schema text comes from the installed ``.msg`` files under
``$AMENT_PREFIX_PATH/share`` (and ``sys.prefix/share``).
"""
from __future__ import annotations

import json
import os
import re
import struct
import sys
from dataclasses import dataclass, field
from typing import Iterable, Iterator, Optional, Union

__all__ = ["BagError", "schema_text", "qos_profiles_yaml", "BagWriter", "TopicInfo", "Bag",
           "open_bag", "iter_messages", "find_msg_file", "METADATA_VERSION", "INFINITE_NS"]

METADATA_VERSION = 9          # rosbag2 Jazzy's BagMetadata version (string QoS policy names)
ROS_DISTRO = "jazzy"
INFINITE_NS = None            # a duration of None means "infinite" (RMW_DURATION_INFINITE)
_RMW_DURATION_INFINITE = (9223372036, 854775807)   # rmw/types.h: {INT64_MAX / 1e9, INT64_MAX % 1e9}

MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_METADATA, _OP_DATA_END = 0x0C, 0x0F
_FOOTER_RECORD = 1 + 8 + 20   # opcode, length, summary_start, summary_offset_start, summary_crc

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")        # channel_id, sequence, log_time, publish_time
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed_size, crc, len(compression)


class BagError(Exception):
    """A bag that cannot be written or read; ``str()`` is one user-facing line."""


# -- message definitions ---------------------------------------------------------------------

# rosbag2_cpp local_message_definition_source.cpp: field types in a .msg ("foo_msgs/Bar" in
# "foo_msgs/Bar[] bar"); primitive types are not dependencies. ``wstring`` is added here: rosbag2
# would look for a package-relative type "pkg/wstring" and fall back to IDL.
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
                         "uint16", "int32", "uint32", "int64", "uint64", "string", "wstring"})
_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TYPE_RE = re.compile(rf"^({_NAME})/(?:({_NAME})/)?({_NAME})$")


def _share_dirs() -> list[str]:
    dirs = []
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) + [sys.prefix]:
        if prefix:
            d = os.path.join(prefix, "share")
            if d not in dirs:
                dirs.append(d)
    return dirs


def _split_type(type_name: str) -> tuple[str, str, str]:
    m = _TYPE_RE.match(type_name)
    if m is None:
        raise BagError(f"message type {type_name!r} is not understood; accepted: 'pkg/msg/Type' "
                       "or 'pkg/Type', e.g. 'sensor_msgs/msg/JointState'")
    return m.group(1), m.group(2) or "msg", m.group(3)


def find_msg_file(type_name: str) -> Optional[str]:
    """Path of the installed ``.msg`` file of ``type_name`` ('pkg/msg/Type' or 'pkg/Type')."""
    try:
        pkg, ns, name = _split_type(type_name)
    except BagError:
        return None
    for share in _share_dirs():
        path = os.path.join(share, pkg, ns, name + ".msg")
        if os.path.isfile(path):
            return path
    return None


_MSG_TEXT_CACHE: dict[str, tuple[str, list[str]]] = {}


def _load_msg(type_name: str, root: str) -> tuple[str, list[str]]:
    """(text, sorted dependencies) of one .msg, as rosbag2's ``MessageSpec``."""
    key = "/".join(_split_type(type_name))
    hit = _MSG_TEXT_CACHE.get(key)
    if hit is not None:
        return hit
    path = find_msg_file(type_name)
    if path is None:
        where = ", ".join(_share_dirs())
        detail = "" if type_name == root else f" (needed by {root})"
        raise BagError(f"unknown message type {type_name!r}{detail}: no .msg definition under "
                       f"{where}; accepted: types of the installed message packages, e.g. "
                       "sensor_msgs/msg/JointState")
    with open(path, encoding="utf-8") as f:
        text = f.read()
    pkg = _split_type(type_name)[0]
    deps = set()
    for m in _MSG_FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        deps.add(t if "/" in t else f"{pkg}/{t}")
    out = (text, sorted(deps))       # std::set<std::string>: lexicographic order
    _MSG_TEXT_CACHE[key] = out
    return out


def schema_text(type_name: str) -> str:
    """The complete ``ros2msg`` definition of ``type_name`` as rosbag2 writes it.

    The root ``.msg`` text, then for every dependency (depth first, each message's dependencies in
    sorted order, no repeats) ``"\\n"``, a line of 80 ``=``, a line ``MSG: pkg/Type`` (the type as
    it is spelled in the referring .msg, e.g. ``MSG: builtin_interfaces/Time``), and its text.
    """
    seen: set[str] = set()

    def append(t: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f"message type {type_name!r}: definitions nest too deep")
        text, deps = _load_msg(t, type_name)
        parts = [text]
        for dep in deps:
            if dep not in seen:
                seen.add(dep)
                parts.append("\n" + "=" * 80 + "\nMSG: " + dep + "\n")
                parts.append(append(dep, depth - 1))
        return "".join(parts)

    return append(type_name, 50)


# -- YAML in rosbag2's (yaml-cpp's) block style ----------------------------------------------

_PLAIN = re.compile(r"^[A-Za-z_/][A-Za-z0-9_./\-]*$")
_NOT_PLAIN = {"true", "false", "yes", "no", "on", "off", "null", "y", "n", "~"}


def _scalar(v) -> str:
    if v is None:
        return "~"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    s = str(v)
    if _PLAIN.match(s) and s.lower() not in _NOT_PLAIN:
        return s
    return json.dumps(s, ensure_ascii=False)   # a YAML double-quoted scalar


def _yaml(node, indent: int = 0) -> list[str]:
    """Block-style lines of a dict/list tree (insertion order), like ``YAML::Dump``."""
    pad = " " * indent
    lines: list[str] = []
    if isinstance(node, dict):
        for k, v in node.items():
            if isinstance(v, dict) and v:
                lines.append(f"{pad}{k}:")
                lines.extend(_yaml(v, indent + 2))
            elif isinstance(v, list):
                lines.append(f"{pad}{k}:")
                lines.extend(_yaml(v, indent + 2) if v else [f"{pad}  []"])
            else:
                lines.append(f"{pad}{k}: {_scalar(None if v == {} else v)}")
        return lines
    for item in node:
        if isinstance(item, (dict, list)) and item:
            sub = _yaml(item, indent + 2)
            lines.append(f"{pad}- {sub[0].lstrip()}")
            lines.extend(sub[1:])
        else:
            lines.append(f"{pad}- {_scalar(item)}")
    return lines


def _duration(ns: Optional[int]) -> dict:
    if ns is None:
        sec, nsec = _RMW_DURATION_INFINITE
    else:
        if ns < 0:
            raise BagError(f"QoS duration {ns} ns is negative; accepted: >= 0 or None (infinite)")
        sec, nsec = divmod(int(ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


_HISTORY = {"system_default", "keep_last", "keep_all", "unknown"}
_RELIABILITY = {"system_default", "reliable", "best_effort", "unknown", "best_available"}
_DURABILITY = {"system_default", "transient_local", "volatile", "unknown", "best_available"}
_LIVELINESS = {"system_default", "automatic", "manual_by_topic", "unknown", "best_available"}


def qos_profiles_yaml(profiles: list[dict]) -> str:
    """``offered_qos_profiles`` as rosbag2 Jazzy writes it (``YAML::Dump`` of a sequence).

    Each input dict: ``history, depth, reliability, durability, deadline_ns, lifespan_ns,
    liveliness, liveliness_lease_duration_ns, avoid_ros_namespace_conventions``; policies as
    rmw's short names ('keep_last', 'reliable', 'transient_local', 'automatic', ...), a duration
    of None = infinite (``{sec: 9223372036, nsec: 854775807}``), 0 = unspecified (``{0, 0}``).
    Missing keys take rmw's defaults (system_default, depth 0, unspecified durations).
    """
    seq = []
    for p in profiles:
        def policy(key: str, allowed: set[str]) -> str:
            v = str(p.get(key, "system_default")).lower()
            if v not in allowed:
                raise BagError(f"QoS {key}={v!r} is not accepted; accepted: {sorted(allowed)}")
            return v
        seq.append({
            "history": policy("history", _HISTORY),
            "depth": int(p.get("depth", 0)),
            "reliability": policy("reliability", _RELIABILITY),
            "durability": policy("durability", _DURABILITY),
            "deadline": _duration(p.get("deadline_ns", 0)),
            "lifespan": _duration(p.get("lifespan_ns", 0)),
            "liveliness": policy("liveliness", _LIVELINESS),
            "liveliness_lease_duration": _duration(p.get("liveliness_lease_duration_ns", 0)),
            "avoid_ros_namespace_conventions": bool(p.get("avoid_ros_namespace_conventions",
                                                          False)),
        })
    return "\n".join(_yaml(seq)) if seq else "[]"


# -- writing ---------------------------------------------------------------------------------

class _WriteThrough:
    """A file object for ``mcap.writer.Writer`` that hands every write to the OS at once.

    mcap wraps a ``RawIOBase`` in a ``BufferedWriter``; this is not one, so each record the
    writer emits (a whole chunk, its message indexes) is in the kernel when ``write`` returns and
    survives a SIGKILL of the writing process.
    """

    def __init__(self, fd: int):
        self._fd = fd
        self._pos = 0

    def write(self, data) -> int:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
            self._pos += n
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def seekable(self) -> bool:
        return False


class BagWriter:
    """Write one ``.mcap`` bag in the rosbag2 layout.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.mcap`` file to create (an existing file is replaced; a directory is refused).
    compression : {"zstd", "lz4", "none"}
        Chunk compression.
    chunk_size : int
        Uncompressed chunk size in bytes at which a chunk is written out (>= 1).
    custom_data : dict[str, str], optional
        ``custom_data`` of the rosbag2 bag information.
    """

    def __init__(self, path, *, compression: str = "zstd", chunk_size: int = 1 << 20,
                 custom_data: Optional[dict[str, str]] = None):
        from mcap import __version__ as mcap_version
        from mcap.writer import CompressionType, Writer

        self.path = os.fspath(path)
        kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                 "none": CompressionType.NONE}
        if compression not in kinds:
            raise BagError(f"compression={compression!r} is not accepted; "
                           "accepted: zstd, lz4, none")
        if not isinstance(chunk_size, int) or chunk_size < 1:
            raise BagError(f"chunk_size={chunk_size!r} is not accepted; accepted: an int >= 1")
        if os.path.isdir(self.path):
            raise BagError(f"{self.path}: is an existing directory; give a new .mcap file path")
        parent = os.path.dirname(os.path.abspath(self.path))
        if not os.path.isdir(parent):
            raise BagError(f"{self.path}: the directory {parent} does not exist")
        try:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        except OSError as exc:
            raise BagError(f"{self.path}: cannot be written ({exc.strerror})") from None
        self.compression = compression
        self._custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._stream = _WriteThrough(self._fd)
        try:
            self._writer = Writer(self._stream, chunk_size=chunk_size,
                                  compression=kinds[compression])
            self._writer.start(profile="ros2",
                               library=f"biped_walker bag.py / mcap {mcap_version}")
        except Exception as exc:
            os.close(self._fd)
            raise BagError(f"{self.path}: cannot start the MCAP writer ({exc})") from None
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._topic_of: dict[int, str] = {}
        self._topic_meta: dict[str, dict] = {}
        self._seq: dict[int, int] = {}
        self._counts: dict[str, int] = {}
        self._start: Optional[int] = None
        self._end: Optional[int] = None
        self._closed = False

    def add_topic(self, topic: str, type_name: str, *, offered_qos_profiles: str,
                  type_hash: str) -> int:
        """Register ``topic`` (schema once per type, one channel per topic); the channel id."""
        self._check_open()
        if topic in self._channels:
            raise BagError(f"topic {topic!r} is already registered in {self.path}")
        pkg, ns, name = _split_type(type_name)
        full = f"{pkg}/{ns}/{name}"
        if full not in self._schemas:
            text = schema_text(full)
            self._schemas[full] = self._writer.register_schema(
                name=full, encoding="ros2msg", data=text.encode("utf-8"))
        cid = self._writer.register_channel(
            topic=topic, message_encoding="cdr", schema_id=self._schemas[full],
            metadata={"offered_qos_profiles": offered_qos_profiles,
                      "topic_type_hash": type_hash})
        self._channels[topic] = cid
        self._topic_of[cid] = topic
        self._topic_meta[topic] = dict(name=topic, type=full, serialization_format="cdr",
                                       offered_qos_profiles=offered_qos_profiles,
                                       type_description_hash=type_hash)
        self._seq[cid] = 0
        self._counts[topic] = 0
        return cid

    def write(self, channel_id: int, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        """Append one serialized (CDR) message; log time = receive time, publish = source time."""
        topic = self._topic_of.get(channel_id)
        if topic is None:
            self._check_open()
            raise BagError(f"channel id {channel_id} is not registered in {self.path}")
        if log_time_ns < 0 or publish_time_ns < 0:
            raise BagError(f"{topic}: message times must be >= 0 ns (got log {log_time_ns}, "
                           f"publish {publish_time_ns})")
        self._seq[channel_id] += 1
        self._writer.add_message(channel_id=channel_id, log_time=log_time_ns, data=data,
                                 publish_time=publish_time_ns, sequence=self._seq[channel_id])
        self._counts[topic] += 1
        if self._start is None or log_time_ns < self._start:
            self._start = log_time_ns
        if self._end is None or log_time_ns > self._end:
            self._end = log_time_ns

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record (e.g. ``biped_walker/parameters``); values are strings."""
        self._check_open()
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    @property
    def message_counts(self) -> dict[str, int]:
        return dict(self._counts)

    def serialized_metadata(self) -> str:
        """The ``rosbag2`` record's ``serialized_metadata`` YAML for what is written so far."""
        start = self._start or 0
        duration = (self._end - self._start) if self._start is not None else 0
        total = sum(self._counts.values())
        fname = os.path.basename(self.path)
        info = {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total,
            "topics_with_message_count": [
                {"topic_metadata": meta, "message_count": self._counts[t]}
                for t, meta in self._topic_meta.items()],
            # rosbag2_compression's fields; MCAP chunk compression is the storage's own business
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [fname],
            "files": [{"path": fname, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": total}],
            "custom_data": dict(self._custom_data) or None,
            "ros_distro": ROS_DISTRO,
        }
        return "\n".join(_yaml(info))

    def close(self) -> None:
        """Write the ``rosbag2`` metadata record, the summary and the footer; idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.add_metadata("rosbag2",
                                      {"serialized_metadata": self.serialized_metadata()})
            self._writer.finish()
        finally:
            os.close(self._fd)

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f"{self.path}: the bag is already closed")

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):  # pragma: no cover - a last resort: a bag without finish() is unreadable
        try:
            if not self._closed:
                self.close()
        except Exception:
            pass


# -- reading ---------------------------------------------------------------------------------

@dataclass
class TopicInfo:
    topic: str
    type: str
    count: int
    qos: str                 # the offered_qos_profiles YAML string
    type_hash: str
    message_encoding: str


@dataclass
class Bag:
    path: str
    size_bytes: int
    profile: str
    library: str
    compression: set
    start_ns: int
    end_ns: int
    duration_ns: int
    message_count: int
    topics: dict
    metadata: dict
    recovered: bool = False
    recovery_note: Optional[str] = None
    # how to read the messages: chunk (offset, length) from the summary, or a linear scan
    # that stops at ``_scan_limit`` (the truncation point of a recovered file)
    _chunks: Optional[list] = field(default=None, repr=False)
    _scan_limit: Optional[int] = field(default=None, repr=False)
    _channels: dict = field(default_factory=dict, repr=False)   # id -> (topic, type)


def _string(buf, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    return bytes(buf[pos:pos + n]).decode("utf-8"), pos + n


def _string_map(buf, pos: int) -> tuple[dict, int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    end = pos + n
    out = {}
    while pos < end:
        k, pos = _string(buf, pos)
        v, pos = _string(buf, pos)
        out[k] = v
    return out, end


def _parse_channel(buf, pos: int) -> tuple[int, int, str, str, dict]:
    cid, sid = struct.unpack_from("<HH", buf, pos)
    topic, p = _string(buf, pos + 4)
    enc, p = _string(buf, p)
    meta, _ = _string_map(buf, p)
    return cid, sid, topic, enc, meta


def _parse_schema(buf, pos: int) -> tuple[int, str, str]:
    (sid,) = _U16.unpack_from(buf, pos)
    name, p = _string(buf, pos + 2)
    enc, p = _string(buf, p)
    return sid, name, enc


_ZSTD = None


def _decompress(compression: str, data, size: int) -> bytes:
    global _ZSTD
    if compression == "":
        return data
    if compression == "zstd":
        if _ZSTD is None:
            import zstandard
            _ZSTD = zstandard.ZstdDecompressor()
        return _ZSTD.decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame
        return lz4.frame.decompress(data)
    raise ValueError(f"unsupported chunk compression {compression!r}")


def _chunk_records(body) -> tuple[str, bytes]:
    """(compression, uncompressed records) of a Chunk record body."""
    _s, _e, usize, _crc, clen = _CHUNK_HEAD.unpack_from(body, 0)
    p = _CHUNK_HEAD.size
    compression = bytes(body[p:p + clen]).decode()
    p += clen
    (rlen,) = _U64.unpack_from(body, p)
    p += 8
    return compression, _decompress(compression, body[p:p + rlen], usize)


class _Scan:
    """A linear pass over the records of a file, tolerant of a truncated tail."""

    def __init__(self, f, size: int, limit: Optional[int] = None):
        self.f, self.size = f, size if limit is None else min(size, limit)
        self.schemas: dict[int, tuple[str, str]] = {}     # id -> (name, encoding)
        self.channels: dict[int, tuple] = {}              # id -> (topic, sid, enc, meta)
        self.truncated_at: Optional[int] = None
        self.complete = False                             # saw the footer
        self.compressions: set[str] = set()
        self.metadata: dict[str, dict] = {}

    def records(self) -> Iterator[tuple[int, int, bytes]]:
        """(opcode, offset, body) of top-level records after the header; stops at truncation."""
        f, pos = self.f, len(MAGIC)
        f.seek(pos)
        while True:
            head = f.read(9)
            if len(head) < 9 or pos + 9 > self.size:
                self.truncated_at = pos
                return
            op, ln = _REC.unpack(head)
            if pos + 9 + ln > self.size:
                self.truncated_at = pos
                return
            body = f.read(ln)
            if len(body) < ln:
                self.truncated_at = pos
                return
            if op == _OP_FOOTER:
                self.complete = True
                return
            yield op, pos, body
            pos += 9 + ln

    def inner(self, buf) -> Iterator[tuple]:
        """Messages of a records buffer (chunk contents); registers schemas and channels."""
        pos, n = 0, len(buf)
        unpack_rec, unpack_msg = _REC.unpack_from, _MSG.unpack_from
        while pos + 9 <= n:
            op, ln = unpack_rec(buf, pos)
            body = pos + 9
            pos = body + ln
            if op == _OP_MESSAGE:
                yield unpack_msg(buf, body), buf[body + 22:pos]
            elif op == _OP_CHANNEL:
                cid, sid, topic, enc, meta = _parse_channel(buf, body)
                self.channels[cid] = (topic, sid, enc, meta)
            elif op == _OP_SCHEMA:
                sid, name, enc = _parse_schema(buf, body)
                self.schemas[sid] = (name, enc)

    def messages(self) -> Iterator[tuple]:
        """((channel_id, seq, log, pub), data) in file order, up to the truncation point."""
        for op, pos, body in self.records():
            if op == _OP_CHUNK:
                try:
                    compression, buf = _chunk_records(body)
                except Exception:      # a damaged last chunk: stop before it
                    self.truncated_at = pos
                    return
                self.compressions.add(compression or "none")
                yield from self.inner(buf)
            elif op in (_OP_MESSAGE, _OP_CHANNEL, _OP_SCHEMA):
                yield from self.inner(_REC.pack(op, len(body)) + body)
            elif op == _OP_METADATA:
                name, p = _string(body, 0)
                self.metadata[name], _ = _string_map(body, p)
            elif op == _OP_DATA_END:
                continue


def _check_path(path: str) -> int:
    if not os.path.exists(path):
        raise BagError(f"{path}: no such file; give the path of a .mcap bag")
    if os.path.isdir(path):
        inside = sorted(n for n in os.listdir(path) if n.endswith(".mcap"))
        hint = f" (it holds {os.path.join(path, inside[0])})" if inside else ""
        raise BagError(f"{path}: is a directory, not an MCAP file{hint}; give the .mcap file")
    size = os.path.getsize(path)
    if size == 0:
        raise BagError(f"{path}: empty file (0 bytes); accepted: an MCAP file with profile 'ros2'")
    return size


def _read_header(f, path: str, size: int) -> tuple[str, str]:
    head = f.read(len(MAGIC) + 9)
    if head[:len(MAGIC)] != MAGIC[:min(len(head), len(MAGIC))]:
        raise BagError(f"{path}: not an MCAP file (it does not start with the MCAP magic bytes); "
                       "accepted: an MCAP file with profile 'ros2'")
    if len(head) < len(MAGIC) + 9:
        raise BagError(f"{path}: truncated inside the MCAP header ({size} bytes); nothing "
                       "can be read; accepted: an MCAP file with profile 'ros2'")
    op, ln = _REC.unpack_from(head, len(MAGIC))
    if op != _OP_HEADER or ln > 1 << 20:
        raise BagError(f"{path}: not an MCAP file (no header record after the magic bytes); "
                       "accepted: an MCAP file with profile 'ros2'")
    body = f.read(ln)
    if len(body) < ln:
        raise BagError(f"{path}: truncated inside the MCAP header ({size} bytes); nothing "
                       "can be read; accepted: an MCAP file with profile 'ros2'")
    try:
        profile, p = _string(body, 0)
        library, _ = _string(body, p)
    except (struct.error, UnicodeDecodeError):
        raise BagError(f"{path}: damaged MCAP header record; accepted: an MCAP file with "
                       "profile 'ros2'") from None
    return profile, library


def _read_summary(f, path: str, size: int):
    """The mcap Summary and the metadata records, or None when the file has no footer/summary."""
    if size < 2 * len(MAGIC) + _FOOTER_RECORD:
        return None
    f.seek(size - len(MAGIC) - _FOOTER_RECORD)
    tail = f.read(len(MAGIC) + _FOOTER_RECORD)
    if tail[-len(MAGIC):] != MAGIC or tail[0] != _OP_FOOTER:
        return None
    summary_start = _U64.unpack_from(tail, 9)[0]
    if summary_start == 0:
        return None
    from mcap.reader import SeekingReader
    try:
        f.seek(0)
        reader = SeekingReader(f)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            return None
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    except Exception as exc:
        raise BagError(f"{path}: damaged MCAP summary section ({exc})") from None
    return summary, metadata


def open_bag(path) -> Bag:
    """Open and validate a bag: the summary when present, else a streaming (recovery) pass.

    Raises
    ------
    BagError
        One line naming the file, what is wrong and what is accepted: missing, a directory,
        empty, not MCAP, truncated inside the header, profile other than 'ros2', a message
        encoding other than 'cdr', a message type with no installed .msg definition.
    """
    path = os.fspath(path)
    size = _check_path(path)
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise BagError(f"{path}: cannot be read ({exc.strerror})") from None
    with f:
        profile, library = _read_header(f, path, size)
        if profile != "ros2":
            raise BagError(f"{path}: MCAP profile is {profile!r}; accepted: 'ros2' (rosbag2 and "
                           "biped-walk bags)")
        found = _read_summary(f, path, size)
        if found is not None:
            summary, metadata = found
            st = summary.statistics
            counts = dict(st.channel_message_counts)
            channels = {cid: (c.topic, c.schema_id, c.message_encoding, dict(c.metadata))
                        for cid, c in summary.channels.items()}
            schemas = {sid: (s.name, s.encoding) for sid, s in summary.schemas.items()}
            chunks = sorted((ci.chunk_start_offset, ci.chunk_length)
                            for ci in summary.chunk_indexes)
            compression = {ci.compression or "none" for ci in summary.chunk_indexes}
            bag = Bag(path=path, size_bytes=size, profile=profile, library=library,
                      compression=compression, start_ns=st.message_start_time,
                      end_ns=st.message_end_time,
                      duration_ns=st.message_end_time - st.message_start_time,
                      message_count=st.message_count, topics={}, metadata=metadata,
                      _chunks=chunks if chunks else None)
        else:
            scan = _Scan(f, size)
            counts: dict[int, int] = {}
            start = end = None
            n = 0
            for (cid, _seq, log, _pub), _data in scan.messages():
                counts[cid] = counts.get(cid, 0) + 1
                n += 1
                if start is None or log < start:
                    start = log
                if end is None or log > end:
                    end = log
            channels, schemas = scan.channels, scan.schemas
            recovered = not scan.complete
            limit = scan.truncated_at if recovered else None
            note = None
            if recovered:
                note = (f"file truncated at byte {scan.truncated_at} of {size} (no summary): "
                        f"read {n} messages up to the last complete chunk")
            bag = Bag(path=path, size_bytes=size, profile=profile, library=library,
                      compression=scan.compressions, start_ns=start or 0, end_ns=end or 0,
                      duration_ns=(end - start) if n else 0, message_count=n, topics={},
                      metadata=scan.metadata, recovered=recovered, recovery_note=note,
                      _scan_limit=limit)
    for cid, (topic, sid, enc, meta) in sorted(channels.items()):
        type_name = schemas.get(sid, ("", ""))[0]
        if enc != "cdr":
            raise BagError(f"{path}: topic {topic!r} has message encoding {enc!r}; "
                           "accepted: 'cdr'")
        if not type_name:
            raise BagError(f"{path}: topic {topic!r} has no schema (message type unknown); "
                           "accepted: channels with a ros2msg schema")
        if find_msg_file(type_name) is None:
            raise BagError(f"{path}: topic {topic!r} has unknown message type {type_name!r} "
                           "(no .msg definition installed); accepted: types of the installed "
                           "message packages, e.g. sensor_msgs/msg/JointState")
        bag._channels[cid] = (topic, type_name)
        prev = bag.topics.get(topic)
        count = counts.get(cid, 0) + (prev.count if prev else 0)
        bag.topics[topic] = TopicInfo(topic=topic, type=type_name, count=count,
                                      qos=meta.get("offered_qos_profiles", ""),
                                      type_hash=meta.get("topic_type_hash", ""),
                                      message_encoding=enc)
    return bag


def iter_messages(bag: Union[Bag, str, os.PathLike], topics: Optional[Iterable[str]] = None
                  ) -> Iterator[tuple[str, str, int, int, bytes]]:
    """Stream ``(topic, type, log_time_ns, publish_time_ns, cdr_bytes)`` in file order.

    One chunk in memory at a time. On a recovered bag it stops at the last complete chunk.
    """
    if not isinstance(bag, Bag):
        bag = open_bag(bag)
    names = bag._channels
    wanted = None
    if topics is not None:
        if isinstance(topics, str):
            topics = [topics]
        want = set(topics)
        wanted = {cid for cid, (t, _) in names.items() if t in want}
    with open(bag.path, "rb") as f:
        scan = _Scan(f, bag.size_bytes, bag._scan_limit)
        if bag._chunks is None:
            source = scan.messages()
        else:
            def chunked():
                for offset, length in bag._chunks:
                    f.seek(offset + 9)
                    body = f.read(length - 9)
                    yield from scan.inner(_chunk_records(body)[1])
            source = chunked()
        for (cid, _seq, log, pub), data in source:
            if wanted is not None and cid not in wanted:
                continue
            tt = names.get(cid)
            if tt is None:
                continue
            yield tt[0], tt[1], log, pub, bytes(data)


# -- benchmark -------------------------------------------------------------------------------

def bench(n: int = 300_000, path: Optional[str] = None) -> dict:
    """Messages per second: the raw ``mcap`` reader against :func:`iter_messages`.

    Writes a bag of ``n`` small (JointState-sized, 64-byte) messages on two topics, then reads it
    back both ways in file order in the same process. Prints and returns the rates and the ratio.
    """
    import tempfile
    import time

    from mcap.reader import make_reader

    tmp = None
    if path is None:
        tmp = tempfile.TemporaryDirectory()
        path = os.path.join(tmp.name, "bench.mcap")
    try:
        qos = qos_profiles_yaml([dict(history="keep_last", depth=10, reliability="reliable",
                                      durability="volatile")])
        t0 = time.perf_counter()
        with BagWriter(path) as w:
            a = w.add_topic("joint_states", "sensor_msgs/msg/JointState",
                            offered_qos_profiles=qos, type_hash="")
            b = w.add_topic("/clock", "rosgraph_msgs/msg/Clock", offered_qos_profiles=qos,
                            type_hash="")
            for i in range(n):
                w.write(a if i % 2 else b, i.to_bytes(8, "little") * 8, i, i)
        t_write = time.perf_counter() - t0

        def raw() -> int:
            with open(path, "rb") as f:
                return sum(len(m.data) for _s, _c, m in
                           make_reader(f).iter_messages(log_time_order=False))

        def ours() -> int:
            return sum(len(m[4]) for m in iter_messages(open_bag(path)))

        rates = {}
        for name, fn in (("mcap_raw", raw), ("iter_messages", ours)):
            best = float("inf")
            for _ in range(3):
                t0 = time.perf_counter()
                total = fn()
                best = min(best, time.perf_counter() - t0)
            assert total == 64 * n, (name, total)
            rates[name] = n / best
        out = dict(messages=n, write_rate=n / t_write, **{f"{k}_rate": v for k, v in rates.items()},
                   ours_over_raw_time=rates["mcap_raw"] / rates["iter_messages"])
        print(f"{n} messages: write {out['write_rate']:,.0f} msg/s; read: mcap raw reader "
              f"{rates['mcap_raw']:,.0f} msg/s, iter_messages {rates['iter_messages']:,.0f} msg/s "
              f"(iter_messages takes {out['ours_over_raw_time']:.2f}x the raw time)")
        return out
    finally:
        if tmp is not None:
            tmp.cleanup()


if __name__ == "__main__":  # pragma: no cover
    if "--bench" in sys.argv[1:]:
        bench()
    else:
        print("usage: python -m biped_sim.bag --bench")
