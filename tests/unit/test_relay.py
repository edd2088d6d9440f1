"""The public relay's sending thread (``biped_sim/ros/_relay.c``), driven through a stand-in for
``rcl_publish_serialized_message`` (a ctypes callback with its signature) that records what it is
given and can be made to block, as a send to a dead reader's port does."""
from __future__ import annotations

import ctypes
import threading

import pytest

from biped_sim.ros import relay as relay_mod

_relay = relay_mod._load()


class _Uint8Array(ctypes.Structure):        # rcutils_uint8_array_t
    _fields_ = [("buffer", ctypes.POINTER(ctypes.c_uint8)), ("buffer_length", ctypes.c_size_t),
                ("buffer_capacity", ctypes.c_size_t), ("allocator", ctypes.c_void_p * 5)]


_PUBLISH = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(_Uint8Array),
                            ctypes.c_void_p)


class Sink:
    """What the relay 'publishes': (publisher address, bytes) in order; ``gate`` holds sends."""

    def __init__(self, rc: int = 0, blocked: bool = False):
        self.got: list[tuple[int, bytes]] = []
        self.rc = rc
        self.gate = threading.Event()
        self.entered = threading.Event()
        if not blocked:
            self.gate.set()
        self._fn = _PUBLISH(self._publish)

    def _publish(self, publisher, msg, _allocation) -> int:
        self.entered.set()
        self.gate.wait(30.0)
        m = msg.contents
        self.got.append((publisher, ctypes.string_at(m.buffer, m.buffer_length)))
        return self.rc

    @property
    def address(self) -> int:
        return ctypes.cast(self._fn, ctypes.c_void_p).value


def test_every_message_in_order_with_identical_bytes():
    sink = Sink()
    r = _relay.Relay(sink.address, 5000, relay_mod.GATHER_S, True)
    sent = [(1 + i % 2, bytes([i % 256]) * (i % 97) + i.to_bytes(4, "little")) for i in range(3000)]
    for pub, data in sent:
        assert r.put(pub, data) is True
    assert r.stop(10.0) is True                   # stop sends what is queued first
    assert sink.got == sent
    st = r.stats()
    assert (st["sent"], st["dropped"], st["failed"], st["queued"]) == (3000, 0, 0, 0), st


def test_a_blocked_send_never_blocks_put_and_a_full_queue_drops_the_oldest():
    sink = Sink(blocked=True)
    r = _relay.Relay(sink.address, 3)
    r.put(7, b"m0")
    assert sink.entered.wait(10.0), "the relay thread never began the send"
    for i in range(1, 6):                         # the thread is stuck in m0's send
        assert r.put(7, f"m{i}".encode()) is True
    st = r.stats()
    assert (st["queued"], st["dropped"]) == (3, 2), st       # m1, m2 dropped: keep the last 3
    assert st["busy_s"] > 0.0, st
    sink.gate.set()
    assert r.stop(10.0) is True                   # sends what is queued first
    assert [d for _, d in sink.got] == [b"m0", b"m3", b"m4", b"m5"]
    assert r.put(7, b"late") is False             # stopped: nothing more is queued


def test_a_stop_that_times_out_in_a_send_abandons_the_rest():
    """The writers of a relay whose stop timed out may be destroyed next: once the stuck
    send returns, the thread sends nothing more (the queue is dropped, not sent)."""
    sink = Sink(blocked=True)
    r = _relay.Relay(sink.address, 10)
    r.put(7, b"m0")
    assert sink.entered.wait(10.0), "the relay thread never began the send"
    r.put(7, b"m1")
    assert r.stop(0.05) is False                  # still inside m0's send
    sink.gate.set()
    assert r.stop(10.0) is True
    assert [d for _, d in sink.got] == [b"m0"]


def test_a_relay_collected_while_its_thread_is_stuck_leaves_it_its_state():
    """Dropping the last reference while the thread is inside a send must not free what the
    thread uses: it finishes the send, sends nothing more, and frees the state itself."""
    import gc
    import time
    sink = Sink(blocked=True)
    before = _relay.live_threads()
    r = _relay.Relay(sink.address, 10)
    assert _relay.live_threads() == before + 1
    r.put(7, b"m0")
    r.put(7, b"m1")
    assert sink.entered.wait(10.0), "the relay thread never began the send"
    del r
    gc.collect()
    sink.gate.set()
    t_end = time.monotonic() + 30
    while _relay.live_threads() > before:     # it ends once m0's send returns
        assert time.monotonic() < t_end, "the orphaned relay thread never ended"
        time.sleep(0.01)
    assert [d for _, d in sink.got] == [b"m0"]


def test_a_refused_publish_is_counted_as_failed():
    sink = Sink(rc=1)
    r = _relay.Relay(sink.address, 10)
    r.put(3, b"x")
    r.put(3, b"y")
    assert r.stop(10.0) is True
    st = r.stats()
    assert (st["sent"], st["failed"]) == (0, 2), st


@pytest.mark.parametrize("args", [(0, 10), (1, 0), (1, 10, -0.1), (1, 10, 60.5)])
def test_bad_construction_is_refused(args):
    with pytest.raises(ValueError, match="publish function, capacity >= 1"):
        _relay.Relay(*args)


def test_put_takes_an_address_and_bytes():
    sink = Sink()
    r = _relay.Relay(sink.address, 4)
    with pytest.raises(TypeError):
        r.put(1, "text")
    with pytest.raises(ValueError, match="address 0"):
        r.put(0, b"x")
    with pytest.raises(TypeError, match="2 arguments"):
        r.put(1)
    assert r.stop(10.0) is True
    assert sink.got == []


def _limited_relay(sink, rate: int, burst: int, *publishers, t0: int = 10**12):
    """A relay whose ``publishers`` have a token bucket of ``rate``/s and ``burst``, on a
    clock frozen at ``t0`` ns (the tests move it; no wall time is involved)."""
    r = _relay.Relay(sink.address, 5000)
    r.freeze_clock(t0)
    for p in publishers:
        r.limit(p)
    r.set_rate(rate, burst)
    return r


@pytest.mark.parametrize("rate, burst", [(-1, 1), (2 * 10**9, 1), (10, 0)])
def test_a_bad_rate_or_burst_is_refused(rate, burst):
    r = _relay.Relay(Sink().address, 10)
    with pytest.raises(ValueError, match="0 <= rate <= 1e9 and 1 <= burst"):
        r.set_rate(rate, burst)
    with pytest.raises(ValueError, match="address 0"):
        r.limit(0)
    assert r.stop(10.0) is True


def test_over_the_rate_a_limited_publisher_gets_its_burst_then_one_per_token():
    """A limited publisher starts with ``burst`` messages; with the clock standing still no
    more pass; each 1/rate s brings one more; an unlimited publisher always passes. What is
    left out is not queued and is counted as limited."""
    sink = Sink()
    r = _limited_relay(sink, 10, 7, 1, 2)                    # publishers 1, 2 limited; 3 not
    took = [r.put(1 + i % 3, bytes([i % 256])) for i in range(300)]
    assert [p for p, ok in zip([1 + i % 3 for i in range(300)], took) if ok].count(1) == 7
    assert sum(took) == 7 + 7 + 100
    r.freeze_clock(10**12 + 100_000_000 - 1)                # 0.1 s less 1 ns: no token yet
    assert r.put(1, b"x") is False
    r.freeze_clock(10**12 + 100_000_000)                    # 0.1 s: one token
    assert [r.put(1, b"y"), r.put(1, b"z")] == [True, False]
    r.freeze_clock(10**12 + 100 * 10**9)                    # long after: a whole burst, no more
    assert [r.put(2, b"w") for _ in range(9)] == [True] * 7 + [False] * 2
    assert r.stop(10.0) is True
    st = r.stats()
    assert (st["sent"], st["limited"], st["dropped"]) == (7 + 7 + 100 + 1 + 7, 186 + 2 + 2, 0), st


def test_a_steady_stream_over_the_rate_is_thinned_evenly_not_cut():
    """100 messages/s with a burst of 2, fed at 400/s for 2 s (the clock moved 2.5 ms a
    message): the burst, then every 4th message, evenly through to the end (a bucket that
    only cut after the burst would send the first two only)."""
    sink = Sink()
    r = _limited_relay(sink, 100, 2, 1, t0=10**12)
    took = []
    for i in range(800):
        r.freeze_clock(10**12 + i * 2_500_000)
        took.append(r.put(1, i.to_bytes(4, "little")))
    assert r.stop(10.0) is True
    sent = [i for i, ok in enumerate(took) if ok]
    assert sent[:2] == [0, 1] and len(sent) == 2 + 199, (sent[:8], len(sent))
    assert {b - a for a, b in zip(sent[2:], sent[3:])} == {4}
    assert [int.from_bytes(d, "little") for _p, d in sink.got] == sent
    assert r.stats()["limited"] == 800 - len(sent)


def test_set_rate_lifts_or_sets_the_limit():
    sink = Sink()
    r = _limited_relay(sink, 1, 1, 1)
    assert [r.put(1, b"a"), r.put(1, b"b")] == [True, False]
    r.set_rate(0, 1)                                    # no limit
    assert all(r.put(1, b"c") for _ in range(100))
    r.set_rate(1, 3)                                    # every bucket full again
    assert [r.put(1, b"d") for _ in range(5)] == [True] * 3 + [False] * 2
    assert r.stop(10.0) is True
    assert len(sink.got) == 1 + 100 + 3


def _bundle_of(records):
    from biped_sim.ros import bundle
    b = bundle.Bundle(max_bytes=1 << 20)
    for topic, data in records:
        assert b.add(topic, data, 123) is None
    return b.take()


def test_put_bundle_queues_the_routed_records_byte_for_byte_in_order():
    """A bundle's records (biped_sim/ros/bundle.py) go to the publisher routed for their
    topic index, exactly their CDR bytes, in the bundle's order; unrouted topics are skipped;
    a route set to 0 is off again."""
    from biped_sim.ros import bundle
    t = bundle.BUNDLED
    recs = [(t[i % len(t)], bytes([i]) * (1 + i % 13)) for i in range(40)]
    data = _bundle_of(recs)
    sink = Sink()
    r = _relay.Relay(sink.address, 5000)
    assert r.put_bundle(data) == 0                      # nothing routed yet
    r.route(0, 100)
    r.route(2, 300)
    assert r.put_bundle(data) == sum(1 for topic, _ in recs if topic in (t[0], t[2]))
    r.route(2, 0)
    assert r.put_bundle(data) == sum(1 for topic, _ in recs if topic == t[0])
    assert r.stop(10.0) is True
    want = [(100 if topic == t[0] else 300, d) for topic, d in recs if topic in (t[0], t[2])]
    want += [(100, d) for topic, d in recs if topic == t[0]]
    assert sink.got == want
    # received over shared memory a bundle is padded to 4 bytes: the padding is ignored
    r2 = _relay.Relay(sink.address, 10)
    r2.route(0, 1)
    assert r2.put_bundle(_bundle_of([(t[0], b"abc")]) + b"\0\0") == 1
    assert r2.stop(10.0) is True


def test_a_bundles_last_record_asked_as_a_question_passes_whatever_the_rate():
    """put_bundle(data, question): the bundle's last record, when of topic index ``question``
    (a step start, a heel strike: what a foreign controller answers), is queued over the
    rate; a question index that is not the last record's changes nothing."""
    from biped_sim.ros import bundle
    t = bundle.BUNDLED
    data = _bundle_of([(t[0], b"a"), (t[0], b"b"), (t[1], b"m"), (t[0], b"q")])
    sink = Sink()
    r = _limited_relay(sink, 1, 1, 10, 20)                  # 1/s, a burst of 1, clock frozen
    r.route(0, 10)
    r.route(1, 20)
    assert r.put_bundle(data, 0) == 3               # a (burst), m (its own burst), q (asked)
    assert r.put_bundle(data, 0) == 1               # q only: both buckets are empty
    assert r.put_bundle(data, 1) == 0               # m is not the last record: not asked
    assert r.put_bundle(data) == 0
    assert r.stop(10.0) is True
    assert sink.got == [(10, b"a"), (20, b"m"), (10, b"q"), (10, b"q")]


def _spoilt(data: bytes, how: str) -> bytes:
    return {"cut in the head": data[:3], "cut in a record": data[:17],
            "a record too long": data[:16] + b"\xff" * 4 + data[20:],
            "not CDR little-endian": b"\x00\x00" + data[2:],
            "4 bytes after the records": data + b"\0" * 4,
            "a good record, then a cut one": data[:12] + (len(data) - 16 + 20).to_bytes(4, "little")
            + data[16:] + data[16:36]}[how]


@pytest.mark.parametrize("how", ["cut in the head", "cut in a record", "a record too long",
                                 "not CDR little-endian", "4 bytes after the records",
                                 "a good record, then a cut one"])
def test_put_bundle_refuses_bytes_that_are_not_a_bundle_and_queues_none_of_them(how):
    from biped_sim.ros import bundle
    data = _bundle_of([(bundle.BUNDLED[0], b"x" * 40)])
    sink = Sink()
    r = _relay.Relay(sink.address, 10)
    r.route(0, 1)
    with pytest.raises(ValueError, match="put_bundle: "):
        r.put_bundle(_spoilt(data, how))
    with pytest.raises(ValueError, match="topic index 16 is not in"):
        r.route(16, 1)
    assert r.stop(10.0) is True
    assert sink.got == [] and r.stats()["queued"] == 0


def test_rcl_publish_serialized_is_found_in_the_loaded_librcl():
    import rclpy  # noqa: F401  (loads librcl.so)
    from rclpy.impl.implementation_singleton import rclpy_implementation  # noqa: F401
    assert relay_mod.rcl_publish_serialized_address() > 0


def test_an_unbuilt_relay_is_one_clear_error(monkeypatch):
    """Without the compiled module (no `make venv`): SetupError naming the fix, which the
    console scripts and `biped-walk` print as one line (exit 1), not an ImportError."""
    import sys
    from biped_sim.ros import node_support
    import biped_sim.ros
    monkeypatch.setitem(sys.modules, "biped_sim.ros._relay", None)     # import fails
    monkeypatch.delattr(biped_sim.ros, "_relay", raising=False)
    with pytest.raises(node_support.SetupError, match=r"_relay.c is not built .*run `make venv`"):
        relay_mod._load()


def _fake_relay(names: list, matched: list, ours=("biped_simulator", "biped_recorder")):
    """A PublicRelay's refresh() state over a fake graph: ``names`` (the graph's readers of
    the one public writer) and ``matched`` (its matched count) are lists the test changes."""
    from types import SimpleNamespace as S
    pub = S(topic_name="/hip_torque_cmd", get_subscription_count=lambda: matched[0])
    r = relay_mod.PublicRelay.__new__(relay_mod.PublicRelay)
    r.node = S(get_subscriptions_info_by_topic=lambda _t: [S(node_name=x) for x in names])
    r.pubs = {"hip_torque_cmd": pub}
    r._live, r._matched, r._since = {"hip_torque_cmd": False}, {"hip_torque_cmd": 0}, {"hip_torque_cmd": 0.0}
    r._named, r._ours = {"hip_torque_cmd": (0, 0, True)}, frozenset(ours)
    r._index = {}                                # no bundled topic
    return r


def test_the_stacks_own_readers_of_both_names_get_no_public_copy(monkeypatch):
    """refresh(): the simulator and the recorder read the commands on both names and are not
    sent the public copy; a named foreign reader is at once; an unnamed one after the grace."""
    from biped_sim.ros import node_support
    clock = [100.0]
    monkeypatch.setattr(relay_mod.time, "monotonic", lambda: clock[0])
    names, matched = ["biped_simulator", "biped_recorder"], [2]
    r = _fake_relay(names, matched)
    r.refresh()
    assert not r._live["hip_torque_cmd"]                      # ours only: nothing is sent
    names.append("foreign_echo")
    matched[0] = 3
    r.refresh()
    assert r._live["hip_torque_cmd"]                          # a named foreign reader
    names[-1] = node_support.UNKNOWN_NODE                     # ... not yet named: wait
    matched[0] = 4
    r.refresh()
    assert not r._live["hip_torque_cmd"]
    clock[0] += relay_mod.NAME_GRACE_S + 0.1
    r.refresh()
    assert r._live["hip_torque_cmd"]                          # unnamed past the grace: counted
    names[:] = ["biped_simulator", "biped_recorder"]          # it left
    matched[0] = 2
    r.refresh()
    assert not r._live["hip_torque_cmd"]


def test_a_public_command_writer_counts_only_for_a_named_foreign_node():
    """node_support.hears_command_writer: our controller's relay (named or not yet) is no
    controller; the walk's own copy or a named foreign writer is."""
    from types import SimpleNamespace as S
    from biped_sim.ros import node_support

    def sub(n):
        return S(get_publisher_count=lambda: n, topic_name="/hip_torque_cmd")

    def node(*names):
        return S(get_publishers_info_by_topic=lambda _t: [S(node_name=x) for x in names])
    assert node_support.hears_command_writer(node(), sub(1), sub(0))
    assert not node_support.hears_command_writer(node("biped_controller_public"), sub(0), sub(1))
    assert not node_support.hears_command_writer(node(node_support.UNKNOWN_NODE), sub(0), sub(1))
    assert node_support.hears_command_writer(node("users_controller"), sub(0), sub(1))
    assert not node_support.hears_command_writer(node("users_controller"), sub(0), sub(0))


@pytest.mark.parametrize("prompt", [True, False])
def test_a_prompt_question_lets_the_thread_skip_its_gather(prompt):
    """put_bundle(data, question, prompt=True) (a foreign controller waits for the question)
    to an idle thread: it sends without a gather, and counts it (``prompted``); without prompt,
    or when the last record is not the question, it gathers first. Counted, not timed: the
    thread counts before it sends, and the test waits until the thread is idle again."""
    from biped_sim.ros import bundle
    t = bundle.BUNDLED
    sink = Sink()
    r = _relay.Relay(sink.address, 10, 0.05)
    r.route(0, 10)
    r.route(1, 20)
    r.put_bundle(_bundle_of([(t[1], b"m"), (t[0], b"q")]), 1, True)     # q is not of index 1
    _wait_sent(r, 2)
    assert r.stats()["prompted"] == 0
    r.put_bundle(_bundle_of([(t[1], b"m"), (t[0], b"q")]), 0, prompt)
    _wait_sent(r, 4)
    assert r.stats()["prompted"] == int(prompt)
    assert r.stop(10.0) is True
    assert [d for _, d in sink.got] == [b"m", b"q"] * 2


def test_a_prompt_question_ends_a_gather_already_begun():
    """The thread waits out a gather (60 s here) after a plain bundle; a prompt question queued
    meanwhile ends it at once: both are sent long before the gather would end (a deadline of
    20 s; a lost wake-up fails it). A plain question queued meanwhile does not end it."""
    from biped_sim.ros import bundle
    t = bundle.BUNDLED
    sink = Sink()
    r = _relay.Relay(sink.address, 10, 60.0)
    r.route(0, 10)
    r.put_bundle(_bundle_of([(t[0], b"w")]), 0, True)      # sent at once: the thread is idle after
    _wait_sent(r, 1, timeout=20.0)
    before = r.stats()["prompted"]          # 1, or 0 if the thread was not idle yet at w
    r.put_bundle(_bundle_of([(t[0], b"a")]))
    _wait_for(lambda: r.stats()["gathering"] == 1, "the thread never began its gather")
    r.put_bundle(_bundle_of([(t[0], b"b")]), 0, False)     # a question, not prompt
    assert r.stats()["sent"] == 1                           # still gathering: nothing more sent
    r.put_bundle(_bundle_of([(t[0], b"q")]), 0, True)
    _wait_sent(r, 4, timeout=20.0)
    assert r.stats()["prompted"] == before + 1
    assert r.stop(10.0) is True
    assert [d for _, d in sink.got] == [b"w", b"a", b"b", b"q"]


def test_stop_ends_a_gather_at_once():
    """stop() during a 60 s gather sends what is queued and returns (a deadline of 20 s)."""
    sink = Sink()
    r = _relay.Relay(sink.address, 10, 60.0)
    r.route(0, 5)
    r.put_bundle(_bundle_of([(bundle_topic(), b"w")]), 0, True)    # the thread is idle after
    _wait_sent(r, 1, timeout=20.0)
    r.put(5, b"x")
    _wait_for(lambda: r.stats()["gathering"] == 1, "the thread never began its gather")
    assert r.stop(20.0) is True
    assert sink.got == [(5, b"w"), (5, b"x")]


def bundle_topic() -> str:
    from biped_sim.ros import bundle
    return bundle.BUNDLED[0]


def _wait_for(cond, what: str, timeout: float = 30.0) -> None:
    import time
    t_end = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < t_end, what
        time.sleep(0.005)


def _wait_sent(r, n: int, timeout: float = 30.0) -> None:
    """Until the relay counted ``n`` messages sent: it counts under its lock, which it holds
    until it waits again, so the thread is then idle (or gathering)."""
    _wait_for(lambda: r.stats()["sent"] >= n, f"the relay did not send {n} messages", timeout)


def test_a_foreign_controller_is_a_named_writer_none_of_the_stacks_relays(monkeypatch):
    """ForeignWriters (the public hip torques, at every step start): our controller's relay
    is none, named or not yet; a named foreign writer is at once, an unnamed one never; the
    graph is asked when the matched count changed, then while a writer is unnamed, up to the
    grace."""
    from types import SimpleNamespace as S
    from biped_sim.ros import node_support
    clock, names, asked = [100.0], ["biped_controller_public"], [0]
    monkeypatch.setattr(relay_mod.time, "monotonic", lambda: clock[0])

    def info(_topic):
        asked[0] += 1
        return [S(node_name=x) for x in names]
    sub = S(get_publisher_count=lambda: len(names), topic_name="/hip_torque_cmd")
    w = relay_mod.ForeignWriters(S(get_publishers_info_by_topic=info), sub)
    assert not w.refresh() and not w.refresh()
    assert asked[0] == 1                                    # settled: not asked again
    names.append(node_support.UNKNOWN_NODE)                 # a writer the graph cannot name yet
    assert not w.refresh() and not w.refresh()
    assert asked[0] == 3                                    # asked again while unnamed
    clock[0] += relay_mod.NAME_GRACE_S + 0.1
    assert not w.refresh()                                  # unnamed past the grace: settled
    assert not w.refresh() and asked[0] == 4
    names[-1] = "users_controller"
    names.append("another")                                 # the count changed: asked again
    assert w.refresh()
    names[:] = [node_support.UNKNOWN_NODE]                  # our relay, not named yet
    assert not w.refresh()
    names[:] = ["biped_controller_public"]                  # now named: asked again, ours
    assert not w.refresh()
