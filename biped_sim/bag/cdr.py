"""Decode the CDR bytes of the four message types a walk is rebuilt from, without ROS.

A small little-endian CDR parser (XCDR1, as rmw_fastrtps writes it) for
``sensor_msgs/msg/JointState``, ``geometry_msgs/msg/Vector3Stamped``,
``std_msgs/msg/Float64MultiArray`` and ``diagnostic_msgs/msg/DiagnosticArray``. It builds no
message objects (tuples of floats straight from ``struct``), which makes it several times
faster than ``rclpy.serialization.deserialize_message`` or rosbags' deserializer
(``scripts/bench_analysis.py`` measures it); ``tests/unit/test_bag_crosscheck.py`` checks it
against rosbags' CDR deserializer on every message of the reference bags, and
``tests/unit/test_analysis.py`` against rclpy's.

Alignment is relative to the byte after the 4-byte encapsulation header; with that origin at 4,
4-byte alignment of the relative offset is 4-byte alignment of the absolute one, and 8-byte
alignment means ``off % 8 == 4``.

A message that is not what it claims to be raises ``ValueError``, ``struct.error``,
``IndexError`` or ``UnicodeDecodeError`` (:data:`DECODE_ERRORS`). No rclpy.
"""
from __future__ import annotations

import struct
from typing import Any

from biped_sim.model.units import NS_PER_S

__all__ = ["DECODE_ERRORS", "parse_joint_state", "stamp_fields", "parse_vector3_stamped",
           "parse_float64_multiarray", "parse_diagnostic_array"]

#: what the parsers raise on bytes that are not a message of their type
DECODE_ERRORS = (ValueError, struct.error, IndexError, UnicodeDecodeError)

_U32 = struct.Struct("<I").unpack_from
_STAMP = struct.Struct("<iI").unpack_from
_D3 = struct.Struct("<3d").unpack_from
_DOUBLES: dict[int, Any] = {}


def _doubles(n: int):
    """``unpack_from`` of ``n`` little-endian float64 (one compiled Struct per length)."""
    s = _DOUBLES.get(n)
    if s is None:
        s = _DOUBLES[n] = struct.Struct(f"<{n}d").unpack_from
    return s


def _check_le(d) -> None:
    if len(d) < 16 or d[1] != 1:
        raise ValueError("not little-endian plain CDR (encapsulation "
                         f"{bytes(d[:4]).hex() if len(d) >= 4 else 'missing'})")


def _string(d, off: int) -> tuple[str, int]:
    """A CDR string at ``off`` (4-aligned length including the NUL); (text, offset after)."""
    off += (-off) & 3
    (n,) = _U32(d, off)
    off += 4
    if n == 0 or off + n > len(d):
        raise ValueError("bad string length")
    return bytes(d[off:off + n - 1]).decode("utf-8"), off + n


def stamp_fields(d) -> tuple[int, int]:
    """``(sec, nanosec)`` of the header stamp, as written, of a little-endian CDR message that
    starts with a ``std_msgs/Header`` (a reply that copies a request's stamp copies these)."""
    _check_le(d)
    return _STAMP(d, 4)


def _header(d) -> tuple[int, int]:
    """(stamp ns, offset after header.frame_id) of a message that starts with a std_msgs/Header."""
    sec, nsec = _STAMP(d, 4)
    (n,) = _U32(d, 12)
    return sec * NS_PER_S + nsec, 16 + n


def parse_joint_state(d, want_values: bool = True):
    """``(stamp_ns, position, velocity, effort)`` of a CDR ``sensor_msgs/JointState``.

    Parameters
    ----------
    d : bytes or memoryview
        The serialized message (with its 4-byte encapsulation header).
    want_values : bool
        With False only the stamp and ``len(effort)`` are returned as
        ``(stamp_ns, None, None, n_effort)`` (the arrays are skipped, not unpacked).

    Returns
    -------
    tuple
        ``stamp_ns`` (int, header stamp in ns) and three tuples of float (the joint names are
        skipped).
    """
    _check_le(d)
    stamp, off = _header(d)
    off += (-off) & 3
    (n,) = _U32(d, off)
    off += 4
    for _ in range(n):
        (m,) = _U32(d, off)
        off += 4 + m
        off += (-off) & 3
    out = []
    for _ in range(3):
        off += (-off) & 3
        (m,) = _U32(d, off)
        off += 4
        if m:
            if off & 7 != 4:
                off += 4
            if off + 8 * m > len(d):
                raise ValueError("array runs past the message")
            out.append(_doubles(m)(d, off) if want_values else m)
            off += 8 * m
        else:
            out.append(() if want_values else 0)
    if not want_values:
        return stamp, None, None, out[2]
    return stamp, out[0], out[1], out[2]


def parse_vector3_stamped(d) -> tuple[int, float, float, float]:
    """``(stamp_ns, x, y, z)`` of a CDR ``geometry_msgs/Vector3Stamped``."""
    _check_le(d)
    stamp, off = _header(d)
    off += (-off) & 3
    if off & 7 != 4:
        off += 4
    x, y, z = _D3(d, off)
    return stamp, x, y, z


def parse_float64_multiarray(d) -> tuple[list[str], tuple]:
    """``(dim labels, data)`` of a CDR ``std_msgs/Float64MultiArray``."""
    _check_le(d)
    (n,) = _U32(d, 4)
    off = 8
    labels = []
    for _ in range(n):
        label, off = _string(d, off)
        off += (-off) & 3
        off += 8                               # size, stride
        labels.append(label)
    off += (-off) & 3
    off += 4                                   # data_offset
    (m,) = _U32(d, off)
    off += 4
    if m and off & 7 != 4:
        off += 4
    if off + 8 * m > len(d):
        raise ValueError("array runs past the message")
    return labels, _doubles(m)(d, off) if m else ()


def parse_diagnostic_array(d) -> tuple[int, list[dict]]:
    """``(stamp_ns, [{level, name, message, hardware_id, values: {key: value}}, ...])``.

    ``level`` is the status byte as an int (0 OK, 1 WARN, 2 ERROR, 3 STALE).
    """
    _check_le(d)
    stamp, off = _header(d)
    off += (-off) & 3
    (n,) = _U32(d, off)
    off += 4
    out = []
    for _ in range(n):
        level = d[off]
        off += 1
        name, off = _string(d, off)
        message, off = _string(d, off)
        hw, off = _string(d, off)
        off += (-off) & 3
        (m,) = _U32(d, off)
        off += 4
        values = {}
        for _ in range(m):
            k, off = _string(d, off)
            v, off = _string(d, off)
            values[k] = v
        out.append(dict(level=level, name=name, message=message, hardware_id=hw, values=values))
    return stamp, out


#: the status values that depend on the machine's timing, not on the walk: how often the walk
#: paused for the recorder, and what the public relays sent, dropped or left out over their
#: rate (foreign readers), and how often they cut a gather short (a foreign controller)
TIMING_STATUS_KEYS = frozenset({"recorder_pauses", "relay_sent", "relay_dropped", "relay_limited",
                                "relay_prompted"})


def status_without_timing(d) -> tuple:
    """A ``/diagnostics`` message without :data:`TIMING_STATUS_KEYS`, as a sortable tuple: what
    two runs of one walk must have in common byte for byte elsewhere (deterministic tests)."""
    stamp, statuses = parse_diagnostic_array(d)
    return stamp, tuple((s["level"], s["name"], s["message"], s["hardware_id"],
                         tuple((k, v) for k, v in s["values"].items() if k not in TIMING_STATUS_KEYS))
                        for s in statuses)
