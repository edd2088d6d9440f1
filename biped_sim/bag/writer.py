"""Write MCAP bags in the rosbag2 layout (:class:`BagWriter`), so Foxglove and ``ros2 bag`` read them.

What rosbag2 Jazzy's ``rosbag2_storage_mcap`` writes: header profile ``ros2``; one schema per
type, encoding ``ros2msg``, name ``pkg/msg/Type``, data = :func:`~biped_sim.bag.schema.schema_text`;
one channel per topic, message encoding ``cdr``, metadata ``offered_qos_profiles`` (the
version-9 QoS sequence as YAML text, :func:`~biped_sim.bag.qos.qos_profiles_yaml`) and
``topic_type_hash``; at close, a metadata record ``rosbag2`` with key ``serialized_metadata``:
the YAML of the bag information as ``MCAPStorage::update_metadata`` writes it for
``BagMetadata`` version 9 (:func:`~biped_sim.bag.qos.rosbag2_yaml`; the schema it follows is
``tests/unit/test_rosbag2_metadata.py``, written from rosbag2's ``yaml.hpp``). Every chunk
reaches the OS when written, and a chunk is written out at least every ``max_chunk_age``
seconds (wall clock), so a SIGKILLed writer leaves a recoverable prefix (:mod:`.reader`) that
misses at most about the last second.
"""
from __future__ import annotations

import os
import stat
import struct
import threading
import time
from pathlib import Path
from typing import Callable, Optional, Union

from biped_sim.bag.format import METADATA_VERSION, NO_MESSAGE_TIME, ROS_DISTRO, BagError
from biped_sim.bag.qos import offered_qos_maps, rosbag2_yaml
from biped_sim.bag.schema import schema_text, split_type

# -- writing ---------------------------------------------------------------------------------

class _WriteThrough:
    """A file object for ``mcap.writer.Writer`` that hands every write to the OS at once.

    mcap wraps a ``RawIOBase`` in a ``BufferedWriter``; this is not one, so each record the
    writer emits (a whole chunk, its message indexes) is in the kernel when ``write`` returns and
    survives a SIGKILL of the writing process.
    """

    def __init__(self, fd: int, path: str = ""):
        self._fd = fd
        self._pos = 0
        self._path = path
        #: why writing failed (ENOSPC, EIO, ...): every later write raises it again
        self.failed: Optional[str] = None

    def write(self, data) -> int:
        if self.failed:
            raise BagError(self.failed)
        view = memoryview(data)
        while view:
            try:
                n = os.write(self._fd, view)
            except OSError as exc:
                self.failed = (f"{self._path}: writing the bag failed at byte {self._pos} "
                               f"({exc.strerror}); it holds the chunks written before that "
                               "(read it as a recovered bag)")
                raise BagError(self.failed) from None
            view = view[n:]
            self._pos += n
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def seekable(self) -> bool:
        return False


class _MessageAppender:
    """``mcap.writer.Writer.add_message`` of mcap 1.6.0 with one ``struct.pack`` per message.

    Why hand code: the library's call builds a ``Message`` dataclass and writes its six
    fields through six buffer calls; this appends the same bytes, updates the same
    statistics, chunk times and message index, and ends a chunk at the same size. Measured
    side by side (``scripts/bench_bag_write.py``): about 2 us a message against 5 us, for the
    130-145 messages of every step a recorder writes. It reads the writer's private state, so it is used only with the mcap version it
    was written from (:data:`FOR_MCAP`); with any other the library's ``add_message`` runs.
    ``tests/unit/test_bag.py::test_the_message_appender_writes_what_mcap_writes`` checks
    that both write byte-identical bags.
    """

    FOR_MCAP = "1.6.0"
    #: MCAP Message record: opcode 0x05, record length, channel id, sequence, log time,
    #: publish time (mcap.records.Message.write), then the data
    _HEAD = struct.Struct("<BQHIQQ")
    _OPCODE, _FIXED = 0x05, 22

    def __init__(self, writer):
        from mcap.records import MessageIndex
        self._index_cls = MessageIndex
        self._stats = writer._Writer__statistics
        self._chunk = writer._Writer__chunk_builder
        self._maybe_finalize = writer._Writer__maybe_finalize_chunk

    @classmethod
    def for_writer(cls, writer, version: str) -> Optional["_MessageAppender"]:
        return cls(writer) if version == cls.FOR_MCAP and writer._Writer__chunk_builder else None

    def add(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
            sequence: int) -> None:
        st, cb = self._stats, self._chunk
        if st.message_count == 0 or log_time < st.message_start_time:
            st.message_start_time = log_time
        if log_time > st.message_end_time:
            st.message_end_time = log_time
        st.channel_message_counts[channel_id] += 1
        st.message_count += 1
        if cb.num_messages == 0 or log_time < cb.message_start_time:
            cb.message_start_time = log_time
        if log_time > cb.message_end_time:
            cb.message_end_time = log_time
        index = cb.message_indices.get(channel_id)
        if not index:
            index = cb.message_indices[channel_id] = self._index_cls(channel_id=channel_id,
                                                                     records=[])
        buf = cb.record_writer._buffer          # RecordBuilder.end() replaces it per chunk
        index.records.append((log_time, buf.tell()))
        cb.num_messages += 1
        buf.write(self._HEAD.pack(self._OPCODE, self._FIXED + len(data), channel_id, sequence,
                                  log_time, publish_time))
        buf.write(data)
        self._maybe_finalize()


class BagWriter:
    """Write one ``.mcap`` bag in the rosbag2 layout.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.mcap`` file to create (a directory is refused). Its base name is what
        ``serialized_metadata`` names (``relative_file_paths``, ``files[].path``): write under
        the final name.
    overwrite : bool
        Replace an existing regular file (default False: an existing path is refused, as
        ``ros2 bag record`` refuses an existing output; the check and the creation are one
        atomic ``O_EXCL`` open, so two recorders cannot both take one name).
    compression : {"zstd", "lz4", "none"}
        Chunk compression.
    chunk_size : int
        Uncompressed chunk size in bytes at which a chunk is written out (>= 1).
    custom_data : dict[str, str], optional
        ``custom_data`` of the rosbag2 bag information.
    max_chunk_age : float
        Wall-clock seconds (> 0) after the first message of a chunk at which the chunk is
        written out although it is smaller than ``chunk_size``; checked on every
        :meth:`write` and by :meth:`tick` (call it periodically when no message comes). A
        SIGKILL then loses at most the messages of the last ``max_chunk_age`` seconds plus the
        caller's tick period.
    clock : callable, optional
        Seconds, monotonic (default ``time.monotonic``); for tests.

    :meth:`write`, :meth:`tick`, :meth:`add_metadata` and :meth:`close` may be called from
    different threads (one lock).
    """

    def __init__(self, path, *, compression: str = "zstd", chunk_size: int = 1 << 20,
                 custom_data: Optional[dict[str, str]] = None, max_chunk_age: float = 1.0,
                 clock: Optional[Callable[[], float]] = None, overwrite: bool = False):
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
        if isinstance(max_chunk_age, bool) or not isinstance(max_chunk_age, (int, float)) \
                or not max_chunk_age > 0:
            raise BagError(f"max_chunk_age={max_chunk_age!r} is not accepted; accepted: "
                           "seconds > 0")
        if os.path.isdir(self.path):
            raise BagError(f"{self.path}: is an existing directory; give a new .mcap file path")
        parent = os.path.dirname(os.path.abspath(self.path))
        if not os.path.isdir(parent):
            raise BagError(f"{self.path}: the directory {parent} does not exist")
        if overwrite:
            _refuse_non_regular(self.path, self.path)
        flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if overwrite else os.O_EXCL)
        try:
            self._fd = os.open(self.path, flags, 0o644)
        except FileExistsError:
            raise BagError(_exists_message(self.path, self.path)) from None
        except OSError as exc:
            raise BagError(f"{self.path}: cannot be written ({exc.strerror})") from None
        self.compression = compression
        self.max_chunk_age = float(max_chunk_age)
        self._clock = clock or time.monotonic
        self._lock = threading.Lock()
        self._custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._stream = _WriteThrough(self._fd, self.path)
        try:
            self._writer = Writer(self._stream, chunk_size=chunk_size,
                                  compression=kinds[compression])
            self._writer.start(profile="ros2",
                               library=f"biped_walker bag.py / mcap {mcap_version}")
        except Exception as exc:
            os.close(self._fd)
            raise BagError(f"{self.path}: cannot start the MCAP writer ({exc})") from None
        self._append = _MessageAppender.for_writer(self._writer, mcap_version)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._topic_of: dict[int, str] = {}
        self._topic_meta: dict[str, dict] = {}
        self._seq: dict[int, int] = {}
        self._counts: dict[str, int] = {}
        self._start: Optional[int] = None
        self._end: Optional[int] = None
        self._chunk_since: Optional[float] = None   # clock() at the open chunk's first message
        self.chunks_by_age = 0                       # chunks written out by max_chunk_age
        self._closed = False

    def add_topic(self, topic: str, type_name: str, *,
                  offered_qos_profiles: Union[str, list], type_hash: str) -> int:
        """Register ``topic`` (schema once per type, one channel per topic); the channel id.

        ``offered_qos_profiles``: the publishers' QoS as YAML text (any rosbag2 form, e.g.
        :func:`~biped_sim.bag.qos.qos_profiles_yaml`) or as a version-9 sequence of QoS maps;
        written in the version-9 form, as rosbag2 re-encodes what it reads
        (:func:`~biped_sim.bag.qos.offered_qos_maps`).
        """
        self._check_open()
        if topic in self._channels:
            raise BagError(f"topic {topic!r} is already registered in {self.path}")
        pkg, ns, name = split_type(type_name)
        full = f"{pkg}/{ns}/{name}"
        qos_maps = offered_qos_maps(offered_qos_profiles, topic)
        with self._lock:
            if full not in self._schemas:
                text = schema_text(full)
                self._schemas[full] = self._writer.register_schema(
                    name=full, encoding="ros2msg", data=text.encode("utf-8"))
            cid = self._writer.register_channel(
                topic=topic, message_encoding="cdr", schema_id=self._schemas[full],
                metadata={"offered_qos_profiles": rosbag2_yaml(qos_maps),
                          "topic_type_hash": type_hash})
            self._channels[topic] = cid
            self._topic_of[cid] = topic
            # convert<rosbag2_storage::TopicMetadata>::encode (rosbag2_storage/yaml.hpp)
            self._topic_meta[topic] = dict(name=topic, type=full, serialization_format="cdr",
                                           offered_qos_profiles=qos_maps,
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
        with self._lock:
            self._check_open()
            self._seq[channel_id] += 1
            before = self._stream.tell()
            if self._append is not None:
                self._append.add(channel_id, log_time_ns, data, publish_time_ns,
                                 self._seq[channel_id])
            else:
                self._writer.add_message(channel_id=channel_id, log_time=log_time_ns, data=data,
                                         publish_time=publish_time_ns,
                                         sequence=self._seq[channel_id])
            self._counts[topic] += 1
            if self._start is None or log_time_ns < self._start:
                self._start = log_time_ns
            if self._end is None or log_time_ns > self._end:
                self._end = log_time_ns
            now = self._clock()
            if self._stream.tell() != before:      # chunk_size reached: that chunk went out
                self._chunk_since = None
            elif self._chunk_since is None:
                self._chunk_since = now
            elif now - self._chunk_since >= self.max_chunk_age:
                self._age_out()

    def tick(self) -> bool:
        """Write the open chunk out if its first message is ``max_chunk_age`` s old; True if so.

        For a recorder's timer: with no message arriving :meth:`write` never runs, and the last
        chunk would wait in memory until the next message or :meth:`close`.
        """
        with self._lock:
            if self._closed or self._chunk_since is None:
                return False
            if self._clock() - self._chunk_since < self.max_chunk_age:
                return False
            self._age_out()
            return True

    def _age_out(self) -> None:
        # mcap 1.6.0's public Writer.flush(): "Finishes the chunk in progress, if any, writes
        # everything buffered so far to the output stream, and flushes the stream" (a chunk
        # with no messages is not written); _WriteThrough hands it to the OS at once
        self._writer.flush()
        self._chunk_since = None
        self.chunks_by_age += 1

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record (e.g. ``biped_walker/parameters``); values are strings."""
        with self._lock:
            self._check_open()
            self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    @property
    def message_counts(self) -> dict[str, int]:
        return dict(self._counts)

    def bag_metadata(self) -> dict:
        """The rosbag2 ``BagMetadata`` of what is written so far, as the YAML tree
        ``convert<rosbag2_storage::BagMetadata>::encode`` (rosbag2_storage 0.26 ``yaml.hpp``)
        builds: its keys in its order; ``SequentialWriter`` (rosbag2_cpp) fills the values.

        With no message, ``starting_time`` stays ``SequentialWriter::init_metadata``'s
        ``nanoseconds::max()`` (:data:`~biped_sim.bag.format.NO_MESSAGE_TIME`), duration 0.
        """
        start = NO_MESSAGE_TIME if self._start is None else self._start
        duration = 0 if self._start is None else self._end - self._start
        total = sum(self._counts.values())
        fname = os.path.basename(self.path)     # SequentialWriter: strip_parent_path
        return {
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

    def serialized_metadata(self) -> str:
        """The ``rosbag2`` record's ``serialized_metadata``: ``YAML::Dump`` of :meth:`bag_metadata`."""
        return rosbag2_yaml(self.bag_metadata())

    def close(self) -> None:
        """Write the ``rosbag2`` metadata record, the summary and the footer; idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                if self._stream.failed:
                    raise BagError(self._stream.failed)
                self._writer.add_metadata("rosbag2",
                                          {"serialized_metadata": self.serialized_metadata()})
                self._writer.finish()
            finally:
                os.close(self._fd)

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f"{self.path}: the bag is already closed")
        if self._stream.failed:              # nothing more after a failed write
            raise BagError(self._stream.failed)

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


def check_bag_path(bag: str, overwrite: bool = False) -> str:
    """``bag`` as an output path: a ``.mcap`` file name in an existing folder, not an existing
    file unless ``overwrite`` (and then a regular one); BagError if not. Called before any
    node starts, so a refused name costs nothing."""
    if not bag:
        raise BagError("--bag '': is empty; give a file name such as walk.mcap")
    p = Path(bag)
    if p.is_dir():
        raise BagError(f"--bag {bag}: is a directory; give a file name such as {bag}/walk.mcap")
    if not p.parent.exists():
        raise BagError(f"--bag {bag}: the folder {p.parent} does not exist")
    if p.suffix != ".mcap":
        raise BagError(f"--bag {bag}: the file name must end in .mcap")
    if os.path.lexists(p):
        if not overwrite:
            raise BagError(_exists_message(f"--bag {bag}", p))
        _refuse_non_regular(f"--bag {bag}", p)
    return str(p)


def _exists_message(what: str, path) -> str:
    try:
        size = f"{os.stat(path).st_size:,} bytes"
    except OSError:
        size = "a dangling link"
    return (f"{what}: exists ({size}); it is never replaced without --overwrite: give a new "
            "name, or add --overwrite to replace it")


def _refuse_non_regular(what: str, path) -> None:
    """A FIFO, a device or a socket is never a bag (opening a FIFO would block)."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return
    if not stat.S_ISREG(mode):
        raise BagError(f"{what}: is not a regular file (a FIFO, a device or a socket); "
                       "give a .mcap file path")
