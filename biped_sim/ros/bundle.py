"""The recorder's copy of the simulator's stream, bundled: one message per burst, not per sample.

Across hosts every DDS message is a UDP datagram of its own, and on a veth pair (the test
tier's hosts, :mod:`tests.hosts.netns`) the receiver's input runs on the sender's thread: the
simulator paid for each of the about 140 messages a step sends the recorder (``/clock`` and
``joint_states`` per swing sample, the markers, the heel strike, the step summary). Measured
(``scripts/bench_hosts.py --steps 1000 --repeat 3``, 2026-12-24): 0.857, 0.791, 0.537 of the
one-host ``--processes`` rate with one message per sample, 0.695, 0.868, 0.846 when the
swing samples were nearly all left out (``publish_rate`` 2 Hz): the per-message cost was the
gap. So the simulator sends the recorder its five ``bundled`` topics (``msg_configs/topics.yaml``)
in bundles on the hidden ``_biped/record``: a ``std_msgs/UInt8MultiArray`` whose data is a
sequence of records

    uint16 topic index (in :data:`BUNDLED`), uint32 length n, int64 source time [ns], n bytes

(little-endian, unaligned), each ``n`` bytes the message's CDR exactly as the public writer
publishes it. The recorder stores each under its topic with ``log_time`` the bundle's receive
time and ``publish_time`` the source time written here (the simulator's wall clock when the
message was made). A bundle goes out before every message the controller answers (a step
start, a heel strike: so the bag never has an answer before its question), at the end of
every burst of swing samples, before every status, and when it would exceed
:data:`MAX_BYTES`. Foreign readers get one message per sample from the public relay
(:mod:`biped_sim.ros.relay`, which takes each bundle whole and thins the sample streams to
``relay_rate``); the controller gets its step starts and heel strikes on its own hidden
topics. No rclpy here.
"""
from __future__ import annotations

import struct
from typing import Iterator, Optional

from biped_sim.bag import contract

#: the topics a bundle carries, in the order of their index in a record
BUNDLED = contract.bundled_topics()
_INDEX = {t: i for i, t in enumerate(BUNDLED)}
#: a record's head: topic index, payload length, source time ns
_RECORD = struct.Struct("<HIq")
#: a std_msgs/UInt8MultiArray's CDR before its data: encapsulation (CDR little-endian, options
#: 0), layout.dim = [] (length 0), layout.data_offset = 0, then the data's length
_HEAD = struct.Struct("<4sIII")
_ENCAPSULATION = b"\x00\x01\x00\x00"
#: payload bytes above which a bundle is sent before the next record is added. A bundle is one
#: UDP datagram (below Fast DDS's 65,500 bytes), cut by IP into MTU-sized fragments, and losing
#: one loses the datagram: at 10 % loss a 48 kB bundle (33 fragments of a 1500-byte MTU) gets
#: through 3 % of the time, an 8 kB one (6 fragments) 53 %, so repairs still succeed. A swing of
#: the paper's walk at 50 Hz is about 20 kB: 3 bundles, and one for the step start
MAX_BYTES = 8_000


class BundleError(ValueError):
    """A ``_biped/record`` message that is not a bundle of this format."""


class Bundle:
    """The records of the next bundle, and the CDR bytes of a full one."""

    def __init__(self, max_bytes: int = MAX_BYTES):
        self.max_bytes = int(max_bytes)
        self._parts: list[bytes] = []
        self._size = 0
        self.sent = 0               # bundles made (taken)

    def __len__(self) -> int:
        return len(self._parts) // 2

    def add(self, topic: str, data: bytes, src_ns: int) -> Optional[bytes]:
        """Add the message ``data`` of ``topic``; returns the bundle to send first when this one
        would exceed ``max_bytes`` (then ``data`` starts the next), else None."""
        full = None
        if self._parts and self._size + _RECORD.size + len(data) > self.max_bytes:
            full = self.take()
        self._parts.append(_RECORD.pack(_INDEX[topic], len(data), src_ns))
        self._parts.append(data)
        self._size += _RECORD.size + len(data)
        return full

    def take(self) -> Optional[bytes]:
        """The CDR bytes of the bundle of the records added so far (None: none), and empty."""
        if not self._parts:
            return None
        payload = b"".join(self._parts)
        self._parts, self._size = [], 0
        self.sent += 1
        return _HEAD.pack(_ENCAPSULATION, 0, 0, len(payload)) + payload


def records(data) -> Iterator[tuple[str, bytes, int]]:
    """The ``(topic, CDR bytes, source ns)`` of a bundle's CDR bytes, in order
    (:class:`BundleError` on bytes of another form)."""
    data = bytes(data)
    if len(data) < _HEAD.size:
        raise BundleError(f"a bundle of {len(data)} bytes: shorter than its {_HEAD.size}-byte head")
    enc, dims, _offset, n = _HEAD.unpack_from(data)
    # a serialized payload reaches a reader padded to 4 bytes (over the shared-memory and UDP
    # transports; not within one process)
    if enc != _ENCAPSULATION or dims != 0 or not 0 <= len(data) - _HEAD.size - n < 4:
        raise BundleError(f"not a bundle: encapsulation {enc.hex()}, {dims} layout dims, data "
                          f"length {n} of {len(data) - _HEAD.size} bytes")
    at, end = _HEAD.size, _HEAD.size + n
    while at < end:
        if at + _RECORD.size > end:
            raise BundleError(f"a bundle's record head cut at byte {at} of {end}")
        index, size, src = _RECORD.unpack_from(data, at)
        at += _RECORD.size
        if index >= len(BUNDLED) or at + size > end:
            raise BundleError(f"a bundle's record at byte {at}: topic index {index} "
                              f"(of {len(BUNDLED)}), {size} bytes (of {end - at} left)")
        yield BUNDLED[index], data[at:at + size], src
        at += size
