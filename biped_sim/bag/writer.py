"""Write MCAP bags in the rosbag2 layout (:class:`BagWriter`), so Foxglove and ``ros2 bag`` read them.

What rosbag2 Jazzy's ``rosbag2_storage_mcap`` writes: header profile ``ros2``; one schema per
type, encoding ``ros2msg``, name ``pkg/msg/Type``, data = :func:`~biped_sim.bag.schema.schema_text`;
one channel per topic, message encoding ``cdr``, metadata ``offered_qos_profiles``
(:func:`~biped_sim.bag.qos.qos_profiles_yaml`) and ``topic_type_hash``; at close, a metadata
record ``rosbag2`` with key ``serialized_metadata``: the YAML of the bag information as
``MCAPStorage::update_metadata`` writes it (:func:`~biped_sim.bag.qos.rosbag2_yaml`). Every chunk reaches the OS when written, so a
SIGKILLed writer leaves a recoverable prefix (:mod:`.reader`).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

from biped_sim.bag.format import METADATA_VERSION, ROS_DISTRO, BagError
from biped_sim.bag.qos import rosbag2_yaml
from biped_sim.bag.schema import schema_text, split_type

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
        pkg, ns, name = split_type(type_name)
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
        return rosbag2_yaml(info)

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


def check_bag_path(bag: str) -> str:
    """``bag`` as an output path: a ``.mcap`` file name in an existing folder; BagError if not."""
    p = Path(bag)
    if p.is_dir():
        raise BagError(f"--bag {bag}: is a directory; give a file name such as {bag}/walk.mcap")
    if not p.parent.exists():
        raise BagError(f"--bag {bag}: the folder {p.parent} does not exist")
    if p.suffix != ".mcap":
        raise BagError(f"--bag {bag}: the file name must end in .mcap")
    return str(p)
