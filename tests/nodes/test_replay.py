"""In-process replay: :mod:`biped_sim.ros.player` (with :mod:`biped_sim.bag.playback`) through
:func:`biped_sim.app.replay.replay`, and :func:`biped_sim.app.check_controller.check_controller`.

Bags come from the real entrypoint (:func:`biped_sim.app.run.run`). A live subscriber in its own
rclpy Context on the test's domain receives the replayed serialized bytes (``raw=True``); its
readers keep every sample (deep history), so it is drained after the replay returns, and the
replay waits for it (``wait_for_subscribers``) instead of the test sleeping. Every other
synchronisation is a condition waited for with a deadline (:meth:`Listener.wait`: the graph
showing a publisher, a count of received messages), never a fixed sleep. DDS delivers in
order per topic (per writer), not across topics: per-topic sequences are compared with the
bag's, and the cross-topic publish order is checked through ``on_publish``. Timing is measured
and printed, never asserted. Domain ids 62, 70-81 and 85-88, one per test; the CLI tests are in
tests/e2e/test_replay_cli.py.
"""
from __future__ import annotations

import threading
import time
from typing import Callable

import pytest

from biped_sim.app.check_controller import check_controller, format_check
from biped_sim.app.replay import replay
from biped_sim.bag.format import BagError
from biped_sim.bag.playback import Controls, Pacer, ReplayOptions, ReplayReport
from biped_sim.bag.qos import ROSBAG2_DEFAULT_DEPTH, parse_offered_qos, playback_qos
from biped_sim.bag.reader import iter_messages, open_bag
from biped_sim.model.params import RunSettings, WalkerParams
from biped_sim.model.units import NS_PER_S
from biped_sim.ros import player

# deadline of every condition a test waits for (wall s): the first wait after starting a
# `replay` subprocess includes Python start-up, the rclpy import and DDS discovery on loaded
# cores; a long deadline only costs time when something is broken
WAIT_S = 60.0


# -- bags from `run` -------------------------------------------------------------------------
def _make_bag(tmp_path_factory, name: str, domain: int, steps: int, **walker):
    from biped_sim.ros.node_support import StopFlag
    from biped_sim.app.run import run
    path = str(tmp_path_factory.mktemp("bags") / f"{name}.mcap")
    report = run(WalkerParams().replace(**walker), RunSettings(steps=steps), bag=path,
                 domain_id=domain, progress=False, stop=StopFlag())   # no signal handlers
    assert report.state in ("done", "fell"), f"{name}: run ended {report.state}: {report.message}"
    return path, report


@pytest.fixture(scope="module")
def short_bag(tmp_path_factory):
    """Linear plant, exact law, 3 steps: a few hundred messages on every topic."""
    return _make_bag(tmp_path_factory, "short", 70, 3, torque_law="exact")[0]


@pytest.fixture(scope="module")
def linear_exact_bag(tmp_path_factory):
    return _make_bag(tmp_path_factory, "linear_exact", 71, 20, torque_law="exact")[0]


@pytest.fixture(scope="module")
def paper_bag(tmp_path_factory):
    path, report = _make_bag(tmp_path_factory, "paper", 72, 40, torque_law="paper")
    assert report.state == "fell", f"the paper law (12) is expected to fall; {report.state}"
    return path


@pytest.fixture(scope="module")
def cubic_exact_bag(tmp_path_factory):
    return _make_bag(tmp_path_factory, "cubic_exact", 73, 12, torque_law="exact",
                     plant="cubic")[0]


def unpadded(got: list[bytes], want: list[bytes]) -> list[bytes]:
    """``got`` with the RTPS alignment padding removed where it is exactly that.

    Between processes Fast DDS pads a serialized payload with zeros to a multiple of 4 bytes
    (the receiver's ``raw=True`` bytes are then up to 3 bytes longer); within one process
    (intra-process delivery) the bytes are passed as published. A received message equal to
    the published one plus that padding is reported as the published one; anything else is
    left as received, so the comparison fails.
    """
    out = []
    for i, g in enumerate(got):
        w = want[i] if i < len(want) else None
        pad = len(g) - len(w) if w is not None else -1
        if w is not None and 0 < pad < 4 and len(g) % 4 == 0 and g[:len(w)] == w \
                and g[len(w):] == bytes(pad):
            out.append(w)
        else:
            out.append(g)
    return out


def bag_sequences(path, topics=None, window=None) -> dict[str, list[bytes]]:
    """Per-topic message bytes of the bag in file order (optionally a log-time window)."""
    out: dict[str, list[bytes]] = {}
    for t, _ty, log, _pub, data in iter_messages(open_bag(path)):
        if topics is not None and t not in topics:
            continue
        if window is not None and not window[0] <= log <= window[1]:
            continue
        out.setdefault(t, []).append(data)
    return out


# -- a live subscriber -----------------------------------------------------------------------
class Listener:
    """Raw subscriptions to ``topics`` (name -> type) in a private Context on ``domain``."""

    DEPTH = 100_000

    def __init__(self, domain: int, topics: dict[str, str], qos: dict[str, dict]):
        from biped_sim.ros import node_support
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        self.ctx = node_support.init_context([], domain)
        self.node = Node("replay_test_listener", context=self.ctx)
        self.got: dict[str, list[bytes]] = {}
        self.order: list[str] = []
        for t, ty in topics.items():
            self.subscribe(t, ty, qos[t])
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def subscribe(self, topic: str, type_name: str, qos: dict) -> None:
        """A raw subscription to ``topic`` (also after construction)."""
        from biped_sim.ros import node_support
        d = dict(qos, history="keep_all", depth=self.DEPTH)   # as the recorder: no loss
        self.got[topic] = []
        self.node.create_subscription(node_support.msg_class(type_name), topic, self._cb(topic),
                                      player.qos_profile(d), raw=True)

    def wait(self, done: Callable[[], bool], missing: Callable[[], str],
             timeout: float = WAIT_S) -> None:
        """Spin until ``done()``; after ``timeout`` s fail with ``missing()`` (what is absent)."""
        t_end = time.monotonic() + timeout
        while not done():
            assert time.monotonic() < t_end, f"not within {timeout:g} s: {missing()}"
            self.ex.spin_once(timeout_sec=0.02)

    def offered(self, topic: str, node_name: str = player.NODE_NAME) -> list[tuple[str, str]]:
        """(reliability, durability) of each publisher of ``node_name`` on ``topic`` in this
        participant's graph."""
        return [(i.qos_profile.reliability.name, i.qos_profile.durability.name)
                for i in self.node.get_publishers_info_by_topic(topic) if i.node_name == node_name]

    def _cb(self, topic):
        def callback(data):
            self.got[topic].append(bytes(data))
            self.order.append(topic)
        return callback

    @property
    def total(self) -> int:
        return sum(len(v) for v in self.got.values())

    def drain(self, until=None, timeout: float = 20.0, quiet: float = 0.5) -> None:
        """Spin until ``until()`` is true, else until ``quiet`` s without a message (or timeout)."""
        t_end = time.monotonic() + timeout
        last_n, last_t = -1, time.monotonic()
        while time.monotonic() < t_end:
            if until is not None and until():
                return
            self.ex.spin_once(timeout_sec=0.02)
            if self.total != last_n:
                last_n, last_t = self.total, time.monotonic()
            elif until is None and time.monotonic() - last_t > quiet:
                return

    def close(self) -> None:
        import rclpy
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def bag_listener(path, domain, topics=None, rename=None) -> Listener:
    """A Listener on the bag's topics (or ``topics``) with their playback QoS; ``rename`` maps a
    bag topic to the live name to subscribe instead (remapping tests)."""
    bag = open_bag(path)
    names = topics or list(bag.topics)
    rename = rename or {}
    types = {rename.get(t, t): bag.topics[t].type for t in names}
    qos = {rename.get(t, t): playback_qos(t, bag.topics[t].qos)[0] for t in names}
    return Listener(domain, types, qos)


def replay_to(listener: Listener, path, **opts) -> ReplayReport:
    """Replay into ``listener`` (after it is matched on every topic) and wait until it has
    received as many messages as were published."""
    published: list[tuple[str, int]] = []
    report = replay(path, ReplayOptions(wait_for_subscribers=1, wait_timeout=20.0,
                                        progress=False, **opts),
                    on_publish=lambda t, log, _d: published.append((t, log)))
    report.published_order = published
    listener.drain(lambda: listener.total >= report.total, timeout=20.0)
    return report


class InThread:
    """``replay(path, opts)`` in a thread, so that a test can watch the live graph meanwhile;
    ``stop()`` ends it (as SIGINT) and joins it."""

    def __init__(self, path, opts: ReplayOptions) -> None:
        self.controls = Controls()
        self.report = self.error = None
        self.thread = threading.Thread(target=self._run, args=(path, opts), daemon=True)
        self.thread.start()

    def _run(self, path, opts) -> None:
        try:
            self.report = replay(path, opts, controls=self.controls)
        except BaseException as exc:   # re-raised in the test's thread by result()
            self.error = exc

    def result(self, listener: Listener, timeout: float = 60.0) -> ReplayReport:
        """Spin ``listener`` until the replay has returned; its report (or its exception)."""
        listener.wait(lambda: not self.thread.is_alive(),
                      lambda: "the replay did not end", timeout=timeout)
        if self.error is not None:
            raise self.error
        return self.report

    def stop(self) -> None:
        if self.thread.is_alive():
            self.controls.signal = "SIGINT"
        self.thread.join(timeout=30.0)


def _no_dupes_in_order(order: list[tuple[str, int]], path, topics=None) -> None:
    want = [(t, log) for t, _ty, log, _p, _d in iter_messages(open_bag(path))
            if topics is None or t in topics]
    assert order == want, "the replay published in a different order than the bag's file order"


# -- pure: QoS from the bag ------------------------------------------------------------------
RECORDED = """- history: unknown
  depth: 0
  reliability: best_effort
  durability: volatile
  deadline:
    sec: 9223372036
    nsec: 854775807
  lifespan:
    sec: 0
    nsec: 0
  liveliness: automatic
  liveliness_lease_duration:
    sec: 9223372036
    nsec: 854775807
  avoid_ros_namespace_conventions: false"""


def test_playback_qos_recorded_profile_with_contract_history():
    from biped_sim.bag import contract
    d, note = playback_qos("/clock", RECORDED)
    assert note is None, note
    assert (d["reliability"], d["durability"]) == ("best_effort", "volatile"), \
        f"/clock: the recorded policies are offered, {d}"
    js = contract.topic("joint_states")
    d, _ = playback_qos("/joint_states", RECORDED.replace("best_effort", "reliable"))
    assert (d["reliability"], d["history"], d["depth"]) == ("reliable", js.history, js.depth), \
        f"unknown recorded history: the contract's {js.history}/{js.depth} expected, {d}"
    d, _ = playback_qos("/not_in_contract", RECORDED)
    assert d["depth"] == ROSBAG2_DEFAULT_DEPTH, f"rosbag2's keep_last 10 expected: {d}"
    d, _ = playback_qos("/x", RECORDED.replace("history: unknown", "history: keep_last")
                           .replace("depth: 0", "depth: 7"))
    assert (d["history"], d["depth"]) == ("keep_last", 7), f"a known depth is kept: {d}"


def test_playback_qos_mixed_offers_and_integer_policies():
    mixed = RECORDED + "\n" + RECORDED.replace("best_effort", "reliable")
    d, note = playback_qos("/clock", mixed)
    assert note and "different" in note, note
    assert d["reliability"] == "reliable" and d["durability"] == "volatile", d
    # rosbag2 before metadata version 9 wrote the rmw enum values
    old = ("- history: 1\n  depth: 5\n  reliability: 2\n  durability: 1\n"
           "  deadline: {sec: 0, nsec: 0}\n  lifespan: {sec: 0, nsec: 0}\n  liveliness: 1\n"
           "  liveliness_lease_duration: {sec: 0, nsec: 0}\n"
           "  avoid_ros_namespace_conventions: false")
    d, _ = playback_qos("/x", old)
    assert (d["history"], d["depth"], d["reliability"], d["durability"]) == \
        ("keep_last", 5, "best_effort", "transient_local"), d
    d, note = playback_qos("/x", "")
    assert note and d["reliability"] == "reliable", (d, note)
    with pytest.raises(BagError, match="not a list"):
        parse_offered_qos("{a: 1}", "/x")


def test_pacer_maps_bag_time_to_wall_time_with_pauses():
    now = [100.0]
    p = Pacer(rate=10.0, clock=lambda: now[0])
    p.start(5 * NS_PER_S)
    assert p.wall_for(6 * NS_PER_S) == pytest.approx(100.1), "1 bag s at rate 10 = 0.1 wall s"
    now[0] = 100.05
    p.toggle()                                  # pause for 2 wall s
    now[0] = 102.05
    assert p.bag_now() == 5 * NS_PER_S + NS_PER_S // 2, "bag time stands still while paused"
    p.toggle()
    assert p.wall_for(6 * NS_PER_S) == pytest.approx(102.1), "a pause shifts every due time"


# -- replay to a live subscriber -------------------------------------------------------------
@pytest.mark.parametrize("rate,domain", [(1.0, 74), (10.0, 75)], ids=["rate1", "rate10"])
def test_replay_delivers_every_message_with_identical_bytes(short_bag, rate, domain):
    lis = bag_listener(short_bag, domain)
    try:
        rep = replay_to(lis, short_bag, rate=rate, domain_id=domain)
    finally:
        lis.close()
    want = bag_sequences(short_bag)
    assert rep.state == "done" and rep.loops == 1, rep
    assert rep.published == {t: len(v) for t, v in want.items()}, rep.published
    for t, seq in want.items():
        assert lis.got[t] == seq, (f"{t} at rate {rate}: received {len(lis.got[t])} of "
                                   f"{len(seq)}, or different bytes / order")
    _no_dupes_in_order(rep.published_order, short_bag)
    print(f"\nNOTE rate {rate}: {rep.total} msgs over {rep.bag_window_s * 1e3:.1f} bag ms, "
          f"played in {rep.play_wall_s * 1e3:.1f} wall ms (ideal "
          f"{rep.bag_window_s / rate * 1e3:.1f}); lateness mean "
          f"{rep.lateness_mean_s * 1e6:.0f} us, max {rep.lateness_max_s * 1e6:.0f} us")


def test_replay_offers_the_recorded_qos(short_bag):
    """The QoS the player offers, as the listener's graph shows it. The player waits until its
    publishers have matched the listener's subscriptions (the player's side of discovery); the
    listener's graph cache may learn of the publishers later, so the first publish on each
    topic waits (with a deadline) until the player's publisher shows in the listener's graph."""
    domain = 76
    lis = bag_listener(short_bag, domain)
    seen = {}

    def look(topic, _log, _data):
        if topic not in seen:
            lis.wait(lambda: bool(lis.offered(topic)),
                     lambda: f"{topic}: no publisher of node {player.NODE_NAME} in the "
                             f"listener's graph (it shows {lis.node.get_publishers_info_by_topic(topic)})")
            seen[topic] = lis.offered(topic)
    try:
        replay(short_bag, ReplayOptions(wait_for_subscribers=1, wait_timeout=20.0,
                                        progress=False, domain_id=domain),
               on_publish=look)
    finally:
        lis.close()
    bag = open_bag(short_bag)
    for t, info in bag.topics.items():
        rec = parse_offered_qos(info.qos, t)[0]
        assert seen[t] == [(rec["reliability"].upper(), rec["durability"].upper())], \
            f"{t}: offered {seen[t]}, recorded {rec['reliability']}/{rec['durability']}"
    assert seen["/diagnostics"] == [("RELIABLE", "TRANSIENT_LOCAL")], seen


def test_loop_plays_the_bag_twice(short_bag):
    domain = 77
    want = bag_sequences(short_bag)
    n = sum(len(v) for v in want.values())
    controls = Controls()
    count = [0]

    def stop_after_two_passes(_t, _log, _d):
        count[0] += 1
        if count[0] == 2 * n:
            controls.signal = "SIGINT"
    lis = bag_listener(short_bag, domain)
    try:
        rep = replay(short_bag, ReplayOptions(loop=True, rate=10.0, wait_for_subscribers=1,
                                              wait_timeout=20.0, progress=False,
                                              domain_id=domain),
                     controls=controls, on_publish=stop_after_two_passes)
        lis.wait(lambda: lis.total >= 2 * n,
                 lambda: f"{lis.total} of {2 * n} messages of two passes received", timeout=20.0)
    finally:
        lis.close()
    assert rep.published == {t: 2 * len(v) for t, v in want.items()}, rep.published
    for t, seq in want.items():
        assert lis.got[t] == seq + seq, f"{t}: the second pass is not the bag again"
    assert rep.state == "stopped" and rep.exit_code == 130, rep


def test_topics_selects_and_exclude_removes(short_bag):
    domain = 78
    lis = bag_listener(short_bag, domain)
    try:
        rep = replay_to(lis, short_bag, rate=10.0, domain_id=domain,
                        topics=["heel_strike", "/hip_torque_cmd", "joint_states"],
                        exclude_topics=["joint_states"])
        lis.drain(timeout=1.0, quiet=0.3)       # nothing else may arrive
    finally:
        lis.close()
    want = bag_sequences(short_bag, topics={"/heel_strike", "/hip_torque_cmd"})
    assert set(rep.published) == set(want), rep.published
    for t in lis.got:
        assert lis.got[t] == want.get(t, []), f"{t}: {len(lis.got[t])} received"


def test_remap_moves_a_topic(short_bag):
    domain = 79
    lis = bag_listener(short_bag, domain, topics=["/joint_states", "/heel_strike"],
                       rename={"/heel_strike": "/replayed/strike"})
    try:
        rep = replay_to(lis, short_bag, rate=10.0, domain_id=domain,
                        topics=["joint_states", "heel_strike"],
                        remap=["heel_strike:=/replayed/strike"])
    finally:
        lis.close()
    want = bag_sequences(short_bag)
    assert rep.topic_names["/heel_strike"] == "/replayed/strike", rep.topic_names
    assert lis.got["/replayed/strike"] == want["/heel_strike"], "remapped topic incomplete"
    assert lis.got["/joint_states"] == want["/joint_states"], "unremapped topic incomplete"


def test_start_offset_and_playback_duration_play_the_window(short_bag):
    bag = open_bag(short_bag)
    logs = sorted(log for _t, _ty, log, _p, _d in iter_messages(bag))
    n = len(logs)            # the window: the middle half of the messages
    s, d = (logs[n // 4] - bag.start_ns) / 1e9, (logs[3 * n // 4] - logs[n // 4]) / 1e9
    order = []
    rep = replay(short_bag, ReplayOptions(rate=10.0, start_offset=s, playback_duration=d,
                                          progress=False, domain_id=80),
                 on_publish=lambda t, log, _d: order.append((t, log)))
    lo = bag.start_ns + int(round(s * 1e9))
    hi = lo + int(round(d * 1e9))
    want = [(t, log) for t, _ty, log, _p, _d in iter_messages(bag) if lo <= log <= hi]
    assert order == want and 0 < len(want) < bag.message_count, (len(order), len(want))
    assert rep.bag_window_s == pytest.approx(d, abs=1e-9)


def clock_replay(path, domain: int, **opts) -> tuple[list[int], list[int], ReplayReport]:
    """A ``--clock`` replay of ``joint_states`` watched on ``/clock`` from the start.

    The listener subscribes to ``/clock`` only, so the player stays in its wait for a
    ``joint_states`` subscriber; once 3 clocks have arrived (all sent while the player was
    waiting), ``joint_states`` is subscribed and the replay runs to its end. Returns the clock
    stamps received while waiting, all clock stamps received, and the report.
    """
    from biped_sim.ros import node_support
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock
    bag = open_bag(path)
    lis = bag_listener(path, domain, topics=["/clock"])
    run = InThread(path, ReplayOptions(topics=["joint_states"], wait_for_subscribers=1,
                                       wait_timeout=30.0, progress=False,
                                       domain_id=domain, **opts))
    try:
        lis.wait(lambda: len(lis.got["/clock"]) >= 3,
                 lambda: f"{len(lis.got['/clock'])} of 3 /clock messages while the player waits")
        waiting = list(lis.got["/clock"])
        lis.subscribe("/joint_states", bag.topics["/joint_states"].type,
                      playback_qos("/joint_states", bag.topics["/joint_states"].qos)[0])
        rep = run.result(lis)
        n_js = rep.published["/joint_states"]
        lis.wait(lambda: len(lis.got["/joint_states"]) >= n_js,
                 lambda: f"{len(lis.got['/joint_states'])} of {n_js} joint_states received")
        lis.drain(lambda: len(lis.got["/clock"]) >= rep.clock_published, timeout=2.0)
    finally:
        run.stop()
        lis.close()

    def stamps(data: list[bytes]) -> list[int]:
        return [node_support.stamp_ns(deserialize_message(b, Clock).clock) for b in data]
    return stamps(waiting), stamps(lis.got["/clock"]), rep


def test_clock_publishes_bag_time_instead_of_the_recorded_clock(short_bag):
    bag = open_bag(short_bag)
    waiting, stamps, rep = clock_replay(short_bag, 81, rate=0.2, clock_hz=200.0)
    assert "/clock" not in rep.published and rep.clock_published >= 2, rep
    assert len(stamps) >= 2, f"only {len(stamps)} /clock messages received"
    assert stamps == sorted(stamps), "the player's clock went backwards"
    assert all(bag.start_ns <= s <= bag.end_ns for s in stamps), \
        f"/clock not in the bag's time: {stamps[:3]}... vs [{bag.start_ns}, {bag.end_ns}]"
    assert set(waiting) == {bag.start_ns}, \
        f"/clock while waiting for subscribers: {waiting[:3]}, not the bag's start {bag.start_ns}"
    assert stamps[-1] > bag.start_ns, "the player's clock never advanced"


def test_clock_stays_in_the_window_of_a_start_offset(short_bag):
    """With --start-offset and --playback-duration the clock is inside the played window."""
    bag = open_bag(short_bag)
    logs = sorted(log for _t, _ty, log, _p, _d in iter_messages(bag, ["/joint_states"]))
    n = len(logs)            # the window: the middle half of the joint_states messages
    offset = (logs[n // 4] - bag.start_ns) / NS_PER_S
    duration = (logs[3 * n // 4] - logs[n // 4]) / NS_PER_S
    lo = bag.start_ns + int(round(offset * NS_PER_S))
    hi = lo + int(round(duration * NS_PER_S))
    waiting, stamps, rep = clock_replay(short_bag, 62, rate=0.5, clock_hz=200.0,
                                        start_offset=offset, playback_duration=duration)
    assert set(waiting) == {lo}, f"/clock while waiting: {waiting[:3]}, not the window's start {lo}"
    assert stamps == sorted(stamps) and all(lo <= s <= hi for s in stamps), \
        f"/clock outside the window [{lo}, {hi}]: {[s for s in stamps if not lo <= s <= hi][:3]}"
    assert rep.published["/joint_states"] > 0, rep


# -- controller regression -------------------------------------------------------------------
@pytest.mark.parametrize("which,domain", [("linear_exact_bag", 85), ("paper_bag", 86),
                                          ("cubic_exact_bag", 87)],
                         ids=["linear_exact", "paper_falls", "cubic_exact"])
def test_check_controller_reproduces_the_recorded_commands(request, which, domain):
    path = request.getfixturevalue(which)
    rep = check_controller(path, {}, domain_id=domain)
    n_start = sum(1 for t, _ty, _l, _p, d in iter_messages(open_bag(path))
                  if t == "/hip_torque_cmd")
    assert rep.state == "equal" and rep.differences == 0, format_check(rep)
    assert rep.torque_checked == n_start and rep.impulse_checked >= 1, format_check(rep)
    assert rep.parameter_source["torque_law"] == "bag", rep.parameter_source


def test_check_controller_reports_a_different_law(cubic_exact_bag):
    rep = check_controller(cubic_exact_bag, {"torque_law": "measured"}, domain_id=88)
    fd = rep.first_difference
    assert rep.state == "differ" and rep.exit_code == 1, format_check(rep)
    assert fd["step"] == 0 and fd["topic"] == "hip_torque_cmd", fd
    assert fd["recorded"]["value"] != fd["replayed"]["value"], fd
    assert fd["recorded"]["stamp_ns"] == fd["replayed"]["stamp_ns"], fd


