"""The recorder's acknowledgement window (biped_sim.ros.ack_window) and the discovery flags
(biped_sim.ros.discovery): pure logic, no ROS graph."""
from __future__ import annotations

import argparse
import os

import pytest

from biped_sim.bag import contract
from biped_sim.ros.ack_window import RESERVE, Ack, AckWindow, ack_labels, parse_ack
from biped_sim.ros import discovery


def test_window_closes_at_window_minus_reserve_and_reopens_on_ack():
    w = AckWindow({"a": 10, "b": 100}, timeout=1.0)
    for i in range(10 - RESERVE):
        assert w.open(), i
        w.count("a")
    assert w.open()                         # sent - acked == window - RESERVE: still room
    w.count("a")
    assert not w.open(), w.outstanding()
    w.ack(Ack({"a": 3, "unknown": 99}), now=0.0)
    assert w.open() and w.outstanding() == {"a": 10 - RESERVE + 1 - 3, "b": 0}


def test_acks_never_go_backwards_and_closed_sticks():
    w = AckWindow({"a": 10}, timeout=1.0)
    w.count("a", 5)
    w.ack(Ack({"a": 4}), 0.0)
    w.ack(Ack({"a": 2}, closed=True, hearing=True), 0.1)    # reordered, older ack
    w.ack(Ack({"a": 3}), 0.2)
    assert w.acked["a"] == 4 and w.closed and w.hearing


def test_stale_only_with_messages_outstanding_after_the_timeout():
    w = AckWindow({"a": 10}, timeout=2.0)
    assert not w.stale(100.0)               # not started: the startup timeout applies
    w.start(0.0)
    assert not w.stale(5.0)                 # nothing outstanding
    w.count("a")
    assert not w.stale(1.9) and w.stale(2.1)
    w.ack(Ack({"a": 1}), 2.2)
    assert not w.stale(10.0)


def test_a_window_not_above_the_reserve_is_refused():
    with pytest.raises(ValueError, match="too small"):
        AckWindow({"a": RESERVE}, timeout=1.0)


def test_contract_windows_are_half_the_writer_depth_and_above_the_reserve():
    from biped_sim.ros.simulator_node import WINDOWED
    for t in WINDOWED:
        top = contract.topic(t)
        assert top.history == "keep_last" and top.window == top.depth // 2 > RESERVE, top
    assert not contract.topic(contract.RECORDER_ACK).recorded
    assert all(t.recorded for t in contract.recorded_topics())
    assert contract.RECORDER_ACK not in {t.name for t in contract.recorded_topics()}


def test_ack_message_round_trip():
    labels = ack_labels(["joint_states", "/clock"])
    assert parse_ack(_ack_msg(",".join(labels), [7, 9, 1, 0])) == \
        Ack({"joint_states": 7, "/clock": 9}, closed=True, hearing=False)
    assert parse_ack(_ack_msg(",".join(labels), [7, 9, 0, 1])).hearing is True
    assert parse_ack(_ack_msg(None, [])) == Ack({}, False, False)


def _ack_msg(label, data):
    """An Int64MultiArray look-alike (``label`` None: no layout dimension)."""
    from types import SimpleNamespace
    dims = [] if label is None else [SimpleNamespace(label=label)]
    return SimpleNamespace(layout=SimpleNamespace(dim=dims), data=data)


@pytest.mark.parametrize("text, expected", [("10.0.0.1;10.0.0.2", "10.0.0.1;10.0.0.2"),
                                            (" host-a.local ; ::1 ", "host-a.local;::1")])
def test_static_peers_accepted(text, expected):
    assert discovery.static_peers(text) == expected


@pytest.mark.parametrize("text", ["", ";", "a b", "-x", "10.0.0.1;bad_host", "x;;y y"])
def test_static_peers_refused_with_the_value(text):
    with pytest.raises(argparse.ArgumentTypeError, match="accepted"):
        discovery.static_peers(text)


def test_apply_discovery_overrides_and_the_message_names_what_is_in_force(monkeypatch):
    monkeypatch.setenv(discovery.RANGE_VAR, "LOCALHOST")
    monkeypatch.delenv(discovery.PEERS_VAR, raising=False)
    discovery.apply_discovery("subnet", "10.1.1.1")
    assert os.environ[discovery.RANGE_VAR] == "SUBNET" and os.environ[discovery.PEERS_VAR] == "10.1.1.1"
    msg = discovery.missing_peers_message(["biped_controller (x)"], 3.0, 42)
    assert msg.startswith("no biped_controller (x) within startup_timeout=3 s")
    assert "ROS_DOMAIN_ID=42" in msg and "ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET" in msg
    assert "ROS_STATIC_PEERS=10.1.1.1" in msg
    discovery.apply_discovery("localhost", None)
    msg = discovery.missing_peers_message(["a", "b"], 1.0, 0)
    assert "no a and no b" in msg and "--discovery subnet" in msg


def test_static_peers_alone_select_the_subnet_transports(monkeypatch):
    """With LOCALHOST rmw_fastrtps's own UDP transport keeps the kernel's socket buffers, which
    overflowed at a recorder on another host (tests/hosts); static peers therefore imply subnet.
    Both variables are restored afterwards: a ROS_STATIC_PEERS left in the environment sent
    the later console-script walks of tests/e2e to 10.2.2.2, and they never met."""
    monkeypatch.setenv(discovery.RANGE_VAR, "LOCALHOST")
    monkeypatch.delenv(discovery.PEERS_VAR, raising=False)
    discovery.apply_discovery(None, "10.2.2.2")
    assert os.environ[discovery.RANGE_VAR] == "SUBNET"
    discovery.apply_discovery("localhost", "10.2.2.2")           # an explicit choice stays
    assert os.environ[discovery.RANGE_VAR] == "LOCALHOST"
    monkeypatch.setenv(discovery.RANGE_VAR, "LOCALHOST")
    discovery.apply_discovery(None, None)                        # nothing given: unchanged
    assert os.environ[discovery.RANGE_VAR] == "LOCALHOST"


def test_the_second_copy_of_a_command_is_dropped_and_memory_stays_bounded():
    """contract.Copies: our controller's public copy of a command (same topic, same stamp) is
    dropped, whichever name brought it first; another topic or stamp is a new command; past
    ``keep`` stamps the oldest is forgotten (the relay's queue cannot hold a copy that late)."""
    c = contract.Copies(keep=3)
    assert c.first("hip", 10) and c.first("impulse", 10)         # per topic
    assert not c.first("hip", 10) and c.dropped == 1
    assert c.first("hip", 20) and c.first("hip", 30) and not c.first("hip", 20)
    assert c.first("hip", 40)                 # 10 is forgotten now: 20, 30, 40 remembered
    assert c.first("hip", 10) and not c.first("hip", 40) and c.dropped == 3
    assert max(len(s) for _o, s in c._seen.values()) == 3


def test_the_commands_are_relayed_by_the_controller_and_the_acknowledgements_are_hidden():
    """Every writer the walk waits on serves no foreign reader: the recorder's acknowledgements
    have only a hidden name, the controller's commands and the heel strikes have the walk's
    own hidden copy beside the relay's public one, and the simulator's busy topics reach the
    recorder in its bundles only (no per-message hidden copy)."""
    assert contract.RECORDER_ACK.startswith(contract.INTERNAL_NS + "/")
    assert contract.relayed_topics(contract.CONTROLLER_NODE) == (contract.HIP_TORQUE_CMD,
                                                                contract.HEEL_IMPULSE_CMD)
    assert set(contract.relayed_topics(contract.SIMULATOR_NODE)) == {
        contract.JOINT_STATES, contract.CLOCK, contract.HEEL_STRIKE, contract.STEP_SUMMARY,
        contract.MARKERS}
    assert contract.own_name(contract.HIP_TORQUE_CMD) == "_biped/hip_torque_cmd"
    assert contract.own_name(contract.HEEL_STRIKE) == "_biped/heel_strike"
    assert [contract.own_name(t) for t in contract.bundled_topics() if t != contract.HEEL_STRIKE] == \
        [contract.JOINT_STATES, contract.CLOCK, contract.STEP_SUMMARY, contract.MARKERS]
    assert contract.relay_node(contract.CONTROLLER_NODE) == "biped_controller_public"
