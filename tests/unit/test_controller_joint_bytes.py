"""The controller takes ``joint_states`` as CDR bytes (``raw=True``): the stamp of every
message, the state of the step start only. What it reads must be what rclpy's own
deserializer reads, for the simulator's messages and for any other encoding a foreign writer
may use; bytes that are no JointState are skipped with one warning, never a traceback."""
from __future__ import annotations

import struct
import types

import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from biped_controller import controller_node
from biped_controller.controller_node import ControllerNode, _joint_state
from biped_sim.ros import node_support


def _msg(sec: int, nsec: int, effort) -> JointState:
    m = JointState(name=["stance_leg", "swing_leg"], position=[0.1913, -0.1913],
                   velocity=[-1.0781, -0.2093], effort=list(effort))
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
    return m


@pytest.mark.parametrize("effort", [(), (0.0, 1.25)])       # a step start, a swing sample
def test_stamp_and_state_equal_rclpy_deserializer(effort):
    data = serialize_message(_msg(12, 345_678_901, effort))
    ref = deserialize_message(data, JointState)
    ns, position, velocity = _joint_state(data)
    assert ns == node_support.stamp_ns(ref.header.stamp) == 12_345_678_901
    assert tuple(position) == tuple(ref.position) and tuple(velocity) == tuple(ref.velocity)
    assert _joint_state(data, stamp_only=True) == (ns, None, None)


def _big_endian_joint_state(sec: int, nsec: int, position, velocity) -> bytes:
    """A JointState in big-endian plain CDR (encapsulation 0x0000), written by hand: legal on
    the wire, though rmw_fastrtps itself writes little-endian."""
    out = bytearray(b"\x00\x00\x00\x00")

    def align(n):
        out.extend(b"\x00" * ((-(len(out) - 4)) % n))

    def u32(v):
        align(4)
        out.extend(struct.pack(">I", v))

    def doubles(xs):
        u32(len(xs))
        if xs:
            align(8)
            out.extend(struct.pack(f">{len(xs)}d", *xs))

    out.extend(struct.pack(">iI", sec, nsec))
    u32(1)
    out.extend(b"\x00")                                  # frame_id ""
    u32(2)
    for name in (b"stance_leg", b"swing_leg"):
        u32(len(name) + 1)
        out.extend(name + b"\x00")
    doubles(position)
    doubles(velocity)
    doubles(())
    return bytes(out)


def test_another_encoding_goes_through_rclpy():
    """Big-endian CDR is not what parse_joint_state reads: the helper must give rclpy's
    reading of the same bytes, which are the values written."""
    data = _big_endian_joint_state(3, 7, (0.25, -0.25), (-1.5, 0.5))
    ref = deserialize_message(data, JointState)
    assert tuple(ref.position) == (0.25, -0.25)                 # the hand encoding is right
    ns, position, velocity = _joint_state(data)
    assert ns == node_support.stamp_ns(ref.header.stamp) == 3_000_000_007
    assert tuple(position) == (0.25, -0.25) and tuple(velocity) == (-1.5, 0.5)


def test_bytes_that_are_no_joint_state_are_skipped_with_one_warning():
    warnings = []
    fake = types.SimpleNamespace(_warned_bad=False, _warn=warnings.append, finished=False,
                                 heard=[])
    fake._bad_message = types.MethodType(ControllerNode._bad_message, fake)
    fake._heard = fake.heard.append
    for _ in range(3):
        ControllerNode.joint_states_callback(fake, b"\x00\x01\x00\x00garbage")
    assert fake.heard == [] and len(warnings) == 1
    assert controller_node.contract.JOINT_STATES in warnings[0]
