"""Read MCAP bags (:func:`open_bag`, :func:`iter_messages`) with a record parser of our own.

Streams chunk by chunk (memory flat in the bag size) and builds no record objects for
messages, which makes it faster than ``mcap.reader``; a file without summary and footer (a
recorder killed mid-run) is read up to its last complete chunk and marked ``recovered``
(``mcap``'s and rosbags' readers refuse such a file). No rclpy.
"""
from __future__ import annotations

import contextlib
import os
import struct
import threading
import zlib
from dataclasses import dataclass, field
from typing import Iterable, Iterator, Optional, Union

from biped_sim.bag.format import (CHUNK_HEAD, FOOTER_RECORD, MAGIC, MSG, OP_CHANNEL, OP_CHUNK,
                                  OP_DATA_END, OP_FOOTER, OP_HEADER, OP_MESSAGE, OP_METADATA,
                                  OP_SCHEMA, REC, U16, U32, U64, BagError)
from biped_sim.bag.schema import find_msg_file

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
    #: read on past a corrupt chunk (``open_bag(..., skip_corrupt=True)``) instead of BagError
    skip_corrupt: bool = False
    #: one line per corrupt chunk skipped (filled while the bag is read)
    skipped: list = field(default_factory=list)


def _string(buf, pos: int) -> tuple[str, int]:
    (n,) = U32.unpack_from(buf, pos)
    pos += 4
    return bytes(buf[pos:pos + n]).decode("utf-8"), pos + n


def _string_map(buf, pos: int) -> tuple[dict, int]:
    (n,) = U32.unpack_from(buf, pos)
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
    (sid,) = U16.unpack_from(buf, pos)
    name, p = _string(buf, pos + 2)
    enc, p = _string(buf, p)
    return sid, name, enc


#: one zstd decompressor per thread, reused across chunks. A ZstdDecompressor is not
#: thread-safe (python-zstandard releases the GIL while it decompresses): one shared by the
#: threads of a process that read bags at once (tests/e2e/test_foreign_readers.py reads four)
#: corrupted the heap and killed the test suite's process with SIGSEGV (a core file showed
#: two threads in it; a CI run that died so a few tests after them most likely too)
#: (tests/unit/test_bag.py::test_threads_read_zstd_chunks_at_once reproduces it).
_ZSTD = threading.local()


def _decompress(compression: str, data, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        dctx = getattr(_ZSTD, "dctx", None)
        if dctx is None:
            import zstandard
            dctx = _ZSTD.dctx = zstandard.ZstdDecompressor()
        return dctx.decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame
        return lz4.frame.decompress(data)
    raise ValueError(f"unsupported chunk compression {compression!r}")


#: what a parser of damaged records raises (a length past the end, a bad UTF-8 string, ...)
MALFORMED = (struct.error, UnicodeDecodeError, IndexError, KeyError, ValueError, OverflowError)


@contextlib.contextmanager
def _malformed(path: str):
    """A damaged record that passed the checks above it (no CRC covers it, e.g. a metadata
    record outside any chunk) is a BagError naming the file, not a traceback (found by the
    fuzz tier: one flipped byte in a length field)."""
    try:
        yield
    except BagError:
        raise
    except MALFORMED as exc:
        what = str(exc).splitlines()[0] if str(exc) else ""
        raise BagError(f"{path}: damaged MCAP records ({type(exc).__name__}: {what}); accepted: "
                       "an intact MCAP file") from None


class CorruptChunk(Exception):
    """A chunk whose records cannot be trusted (CRC mismatch, undecodable); the message
    names the chunk by its byte offset."""


def _chunk_records(body, offset: int) -> tuple[str, bytes]:
    """(compression, uncompressed records) of the Chunk record body at byte ``offset``; its
    CRC (the MCAP chunk's ``uncompressed_crc``, CRC-32 of the records; 0 = not computed) is
    checked: CorruptChunk if it does not match or the chunk does not decode."""
    try:
        _s, _e, usize, crc, clen = CHUNK_HEAD.unpack_from(body, 0)
        p = CHUNK_HEAD.size
        compression = bytes(body[p:p + clen]).decode()
        p += clen
        (rlen,) = U64.unpack_from(body, p)
        p += 8
        records = _decompress(compression, body[p:p + rlen], usize)
    except Exception as exc:              # zstd / lz4 / struct / unicode errors alike
        raise CorruptChunk(f"the chunk at byte {offset} does not decode "
                           f"({type(exc).__name__}: {exc})") from None
    if len(records) != usize:
        raise CorruptChunk(f"the chunk at byte {offset} holds {len(records)} bytes, its header "
                           f"says {usize}")
    if crc and zlib.crc32(records) != crc:
        raise CorruptChunk(f"the chunk at byte {offset} fails its CRC (CRC-32 "
                           f"{zlib.crc32(records):08x}, recorded {crc:08x})")
    return compression, records


def _corrupt(bag_path: str, skip: bool, notes: list, exc: CorruptChunk) -> None:
    """Skip a corrupt chunk (a note in ``notes``) or raise the BagError that names it."""
    if not skip:
        raise BagError(f"{bag_path}: {exc}: the bag is corrupt there (--skip-corrupt reads on "
                       "without that chunk's messages)") from None
    note = f"skipped {exc}"
    if note not in notes:                    # every pass over the bag meets it again
        notes.append(note)


class _Scan:
    """A linear pass over the records of a file, tolerant of a truncated tail."""

    def __init__(self, f, size: int, limit: Optional[int] = None, path: str = "",
                 skip_corrupt: bool = False, skipped: Optional[list] = None):
        self.f, self.size = f, size if limit is None else min(size, limit)
        self.path, self.skip_corrupt = path, skip_corrupt
        self.skipped = [] if skipped is None else skipped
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
            op, ln = REC.unpack(head)
            if pos + 9 + ln > self.size:
                self.truncated_at = pos
                return
            body = f.read(ln)
            if len(body) < ln:
                self.truncated_at = pos
                return
            if op == OP_FOOTER:
                self.complete = True
                return
            yield op, pos, body
            pos += 9 + ln

    def inner(self, buf) -> Iterator[tuple]:
        """Messages of a records buffer (chunk contents); registers schemas and channels."""
        pos, n = 0, len(buf)
        unpack_rec, unpack_msg = REC.unpack_from, MSG.unpack_from
        while pos + 9 <= n:
            op, ln = unpack_rec(buf, pos)
            body = pos + 9
            pos = body + ln
            if op == OP_MESSAGE:
                yield unpack_msg(buf, body), buf[body + 22:pos]
            elif op == OP_CHANNEL:
                cid, sid, topic, enc, meta = _parse_channel(buf, body)
                self.channels[cid] = (topic, sid, enc, meta)
            elif op == OP_SCHEMA:
                sid, name, enc = _parse_schema(buf, body)
                self.schemas[sid] = (name, enc)

    def messages(self) -> Iterator[tuple]:
        """((channel_id, seq, log, pub), data) in file order, up to the truncation point."""
        for op, pos, body in self.records():
            if op == OP_CHUNK:          # whole (a truncated tail stops records() first)
                try:
                    compression, buf = _chunk_records(body, pos)
                except CorruptChunk as exc:
                    _corrupt(self.path, self.skip_corrupt, self.skipped, exc)
                    continue
                self.compressions.add(compression or "none")
                yield from self.inner(buf)
            elif op in (OP_MESSAGE, OP_CHANNEL, OP_SCHEMA):
                yield from self.inner(REC.pack(op, len(body)) + body)
            elif op == OP_METADATA:
                name, p = _string(body, 0)
                self.metadata[name], _ = _string_map(body, p)
            elif op == OP_DATA_END:
                continue


def _check_path(path: str) -> int:
    if not os.path.exists(path):
        raise BagError(f"{path}: no such file; give the path of a .mcap bag")
    if os.path.isdir(path):
        inside = sorted(n for n in os.listdir(path) if n.endswith(".mcap"))
        hint = f" (it holds {os.path.join(path, inside[0])})" if inside else ""
        raise BagError(f"{path}: is a directory, not an MCAP file{hint}; give the .mcap file")
    if not os.path.isfile(path):           # a FIFO would block the read, /dev/zero never end
        raise BagError(f"{path}: not a regular file (a FIFO, a socket or a device); accepted: an "
                       "MCAP file")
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
    op, ln = REC.unpack_from(head, len(MAGIC))
    if op != OP_HEADER or ln > 1 << 20:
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
    if size < 2 * len(MAGIC) + FOOTER_RECORD:
        return None
    f.seek(size - len(MAGIC) - FOOTER_RECORD)
    tail = f.read(len(MAGIC) + FOOTER_RECORD)
    if tail[-len(MAGIC):] != MAGIC or tail[0] != OP_FOOTER:
        return None
    summary_start = U64.unpack_from(tail, 9)[0]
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


def _from_summary(path: str, size: int, profile: str, library: str, found) -> tuple:
    """(Bag, counts by channel, channels, schemas) of a finished file, from its summary."""
    summary, metadata = found
    st = summary.statistics
    counts = dict(st.channel_message_counts)
    channels = {cid: (c.topic, c.schema_id, c.message_encoding, dict(c.metadata))
                for cid, c in summary.channels.items()}
    schemas = {sid: (s.name, s.encoding) for sid, s in summary.schemas.items()}
    chunks = sorted((ci.chunk_start_offset, ci.chunk_length) for ci in summary.chunk_indexes)
    compression = {ci.compression or "none" for ci in summary.chunk_indexes}
    bag = Bag(path=path, size_bytes=size, profile=profile, library=library,
              compression=compression, start_ns=st.message_start_time,
              end_ns=st.message_end_time, duration_ns=st.message_end_time - st.message_start_time,
              message_count=st.message_count, topics={}, metadata=metadata,
              _chunks=chunks if chunks else None)
    return bag, counts, channels, schemas


def _from_scan(f, path: str, size: int, profile: str, library: str,
               skip_corrupt: bool = False) -> tuple:
    """(Bag, counts by channel, channels, schemas) by one linear pass (no summary: recovery)."""
    scan = _Scan(f, size, path=path, skip_corrupt=skip_corrupt)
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
    recovered = not scan.complete
    note = None
    if recovered:
        note = (f"file truncated at byte {scan.truncated_at} of {size} (no summary): "
                f"read {n} messages up to the last complete chunk")
    bag = Bag(path=path, size_bytes=size, profile=profile, library=library,
              compression=scan.compressions, start_ns=start or 0, end_ns=end or 0,
              duration_ns=(end - start) if n else 0, message_count=n, topics={},
              metadata=scan.metadata, recovered=recovered, recovery_note=note,
              _scan_limit=scan.truncated_at if recovered else None,
              skip_corrupt=skip_corrupt, skipped=scan.skipped)
    return bag, counts, scan.channels, scan.schemas


def _add_topics(bag: Bag, counts: dict, channels: dict, schemas: dict) -> None:
    """Fill ``bag.topics`` and ``bag._channels``; BagError for a channel we cannot decode."""
    path = bag.path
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


def open_bag(path, skip_corrupt: bool = False) -> Bag:
    """Open and validate a bag: the summary when present, else a streaming (recovery) pass.

    Every chunk read (here or by :func:`iter_messages`) is checked against its CRC; a corrupt
    one is a BagError naming it, or, with ``skip_corrupt``, is left out and named in
    ``bag.skipped``.

    Raises
    ------
    BagError
        One line naming the file, what is wrong and what is accepted: missing, a directory,
        empty, not MCAP, truncated inside the header, profile other than 'ros2', a message
        encoding other than 'cdr', a message type with no installed .msg definition, a
        corrupt chunk (without ``skip_corrupt``).
    """
    path = os.fspath(path)
    size = _check_path(path)
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise BagError(f"{path}: cannot be read ({exc.strerror})") from None
    with f, _malformed(path):
        profile, library = _read_header(f, path, size)
        if profile != "ros2":
            raise BagError(f"{path}: MCAP profile is {profile!r}; accepted: 'ros2' (rosbag2 and "
                           "biped-walk bags)")
        found = _read_summary(f, path, size)
        if found is not None:
            bag, counts, channels, schemas = _from_summary(path, size, profile, library, found)
            bag.skip_corrupt = skip_corrupt
        else:
            bag, counts, channels, schemas = _from_scan(f, path, size, profile, library,
                                                        skip_corrupt)
    _add_topics(bag, counts, channels, schemas)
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
    with open(bag.path, "rb") as f, _malformed(bag.path):
        scan = _Scan(f, bag.size_bytes, bag._scan_limit, bag.path, bag.skip_corrupt, bag.skipped)
        if bag._chunks is None:
            source = scan.messages()
        else:
            source = (m for records in _summary_chunks(f, bag) for m in scan.inner(records))
        for (cid, _seq, log, pub), data in source:
            if wanted is not None and cid not in wanted:
                continue
            tt = names.get(cid)
            if tt is None:
                continue
            yield tt[0], tt[1], log, pub, bytes(data)


def _summary_chunks(f, bag: Bag) -> Iterator[bytes]:
    """The records of each chunk the summary lists, in file order, each checked (a corrupt
    one raises BagError or, with ``bag.skip_corrupt``, is skipped and noted)."""
    for offset, length in bag._chunks:
        f.seek(offset + 9)
        body = f.read(length - 9)
        try:
            yield _chunk_records(body, offset)[1]
        except CorruptChunk as exc:
            _corrupt(bag.path, bag.skip_corrupt, bag.skipped, exc)


def check_chunks(bag: Bag) -> list[str]:
    """Check every chunk of ``bag`` now (e.g. before a replay publishes anything): BagError
    naming the first corrupt chunk, or with ``bag.skip_corrupt`` the notes of the skipped
    ones. A bag without summary had every chunk checked when it was opened."""
    if bag._chunks is not None:
        with open(bag.path, "rb") as f:
            for _records in _summary_chunks(f, bag):
                pass
    return list(bag.skipped)
