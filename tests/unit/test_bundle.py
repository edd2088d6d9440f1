"""biped_sim.ros.bundle: the simulator's bundles for the recorder hold exactly what was added.

Oracles: rclpy's own ``deserialize_message`` of the bundle as a ``std_msgs/UInt8MultiArray``
(the layout of the head is rosidl's, not the module's), and the records read back against
what was added, byte for byte, in order, with their source times.
"""
from __future__ import annotations

import random

import pytest

from biped_sim.ros.environment import setup_environment

setup_environment()

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from std_msgs.msg import UInt8MultiArray  # noqa: E402

from biped_sim.bag import contract  # noqa: E402
from biped_sim.ros import bundle  # noqa: E402
from biped_sim.ros.bundle import BUNDLED, Bundle, BundleError, records  # noqa: E402


def _messages(n: int, seed: int = 1) -> list[tuple[str, bytes, int]]:
    rng = random.Random(seed)
    return [(rng.choice(BUNDLED), bytes(rng.randrange(256) for _ in range(rng.randrange(1, 400))),
             rng.randrange(-2**62, 2**62)) for _ in range(n)]


def test_the_bundled_topics_are_the_simulators_five_in_file_order():
    assert BUNDLED == (contract.JOINT_STATES, contract.CLOCK, contract.HEEL_STRIKE,
                       contract.STEP_SUMMARY, contract.MARKERS)
    assert all(contract.SIMULATOR_NODE in contract.topic(t).publishers for t in BUNDLED)
    assert not contract.topic(contract.RECORD_BUNDLE).recorded


def test_a_bundle_is_a_uint8_multi_array_of_its_records_in_order():
    msgs = _messages(50)
    b = Bundle(max_bytes=10**9)
    assert all(b.add(*m) is None for m in msgs)
    assert len(b) == 50
    data = b.take()
    assert b.take() is None and len(b) == 0 and b.sent == 1
    decoded = deserialize_message(data, UInt8MultiArray)
    assert decoded.layout.dim == [] and decoded.layout.data_offset == 0
    assert len(decoded.data) == len(data) - 16 == sum(14 + len(d) for _, d, _ in msgs)
    assert list(records(data)) == msgs
    # what rclpy serializes for the same payload is the same bytes
    assert serialize_message(decoded) == data


def test_a_full_bundle_is_returned_before_the_record_that_would_overflow_it():
    msgs = _messages(200, seed=2)
    b = Bundle(max_bytes=2000)
    out = [full for m in msgs if (full := b.add(*m)) is not None]
    out.append(b.take())
    assert b.sent == len(out) > 5
    got = [r for data in out for r in records(data)]
    assert got == msgs
    assert all(len(data) - 16 <= 2000 for data in out)
    # a message larger than max_bytes travels alone
    big = (contract.MARKERS, b"x" * 5000, 7)
    b = Bundle(max_bytes=2000)
    assert b.add(*big) is None
    assert list(records(b.take())) == [big]


@pytest.mark.parametrize("pad", [1, 2, 3])
def test_transport_padding_after_the_data_is_ignored(pad):
    msgs = _messages(3, seed=3)
    b = Bundle()
    for m in msgs:
        b.add(*m)
    assert list(records(b.take() + b"\0" * pad)) == msgs


def test_malformed_bundles_raise_with_what_is_wrong():
    b = Bundle()
    b.add(contract.CLOCK, b"\0" * 12, 5)
    good = b.take()
    with pytest.raises(BundleError, match="shorter than its 16-byte head"):
        list(records(good[:10]))
    with pytest.raises(BundleError, match="not a bundle"):
        list(records(good[:-1]))                # the data length says one byte more
    with pytest.raises(BundleError, match="not a bundle"):
        list(records(good + b"\0" * 4))         # more than padding after the data
    bad_index = bytearray(good)
    bad_index[16:18] = (len(BUNDLED)).to_bytes(2, "little")
    with pytest.raises(BundleError, match=f"topic index {len(BUNDLED)}"):
        list(records(bytes(bad_index)))
    cut = serialize_message(UInt8MultiArray(data=list(good[16:16 + 20])))
    with pytest.raises(BundleError, match="bytes \\(of"):
        list(records(cut))


def test_max_bytes_fits_one_udp_datagram_of_fast_dds():
    assert bundle.MAX_BYTES + 16 + 1000 < 65_500
