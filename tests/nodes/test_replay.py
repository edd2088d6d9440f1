"""biped_sim.app.replay: ``biped-walk replay`` (ros2 bag play) and ``--check-controller``.

Bags come from the real entrypoint (:func:`biped_sim.app.run.run`). A live subscriber in its own
rclpy Context on the test's domain receives the replayed serialized bytes (``raw=True``); its
readers keep every sample (deep history), so it is drained after the replay returns, and the
replay waits for it (``wait_for_subscribers``) instead of the test sleeping. DDS delivers in
order per topic (per writer), not across topics: per-topic sequences are compared with the
bag's, and the cross-topic publish order is checked through ``on_publish``. Timing is measured
and printed, never asserted. Domain ids 70-89, one per test.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from biped_sim.bag.format import BagError
from biped_sim.bag.reader import iter_messages, open_bag
from biped_sim.model.params import RunSettings, WalkerParams
from biped_sim.app import replay
from biped_sim.bag.qos import ROSBAG2_DEFAULT_DEPTH, parse_offered_qos, playback_qos
from biped_sim.model.units import NS_PER_S

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
EXE = [sys.executable, "-m", "biped_sim.app.cli"]
ENV = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
           AMENT_PREFIX_PATH=os.environ.get("AMENT_PREFIX_PATH", sys.prefix), PYTHONPATH=ROOT)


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
        self.got: dict[str, list[bytes]] = {t: [] for t in topics}
        self.order: list[str] = []
        for t, ty in topics.items():
            d = dict(qos[t], history="keep_all", depth=self.DEPTH)   # as the recorder: no loss
            self.node.create_subscription(node_support.msg_class(ty), t, self._cb(t), replay.qos_profile(d),
                                          raw=True)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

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


def replay_to(listener: Listener, path, **opts) -> replay.ReplayReport:
    published: list[tuple[str, int]] = []
    report = replay.replay(path, replay.ReplayOptions(wait_for_subscribers=1, wait_timeout=20.0,
                                              progress=False, **opts),
                       on_publish=lambda t, log, _d: published.append((t, log)))
    report.published_order = published
    listener.drain(lambda: listener.total >= report.total, timeout=20.0)
    return report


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
    p = replay.Pacer(rate=10.0, clock=lambda: now[0])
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
    domain = 76
    lis = bag_listener(short_bag, domain)
    seen = {}

    def look(topic, _log, _data):
        if topic not in seen:
            infos = lis.node.get_publishers_info_by_topic(topic)
            seen[topic] = [(i.qos_profile.reliability.name, i.qos_profile.durability.name)
                           for i in infos if i.node_name == replay.NODE_NAME]
    try:
        replay.replay(short_bag, replay.ReplayOptions(wait_for_subscribers=1, wait_timeout=20.0,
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
    controls = replay.Controls()
    count = [0]

    def stop_after_two_passes(_t, _log, _d):
        count[0] += 1
        if count[0] == 2 * n:
            controls.signal = "SIGINT"
    lis = bag_listener(short_bag, domain)
    try:
        rep = replay.replay(short_bag, replay.ReplayOptions(loop=True, rate=10.0, wait_for_subscribers=1,
                                                    wait_timeout=20.0, progress=False,
                                                    domain_id=domain),
                        controls=controls, on_publish=stop_after_two_passes)
        lis.drain(lambda: lis.total >= 2 * n)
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
    rep = replay.replay(short_bag, replay.ReplayOptions(rate=10.0, start_offset=s, playback_duration=d,
                                                progress=False, domain_id=80),
                    on_publish=lambda t, log, _d: order.append((t, log)))
    lo = bag.start_ns + int(round(s * 1e9))
    hi = lo + int(round(d * 1e9))
    want = [(t, log) for t, _ty, log, _p, _d in iter_messages(bag) if lo <= log <= hi]
    assert order == want and 0 < len(want) < bag.message_count, (len(order), len(want))
    assert rep.bag_window_s == pytest.approx(d, abs=1e-9)


def test_clock_publishes_bag_time_instead_of_the_recorded_clock(short_bag):
    domain = 81
    bag = open_bag(short_bag)
    from biped_sim.ros import node_support
    lis = bag_listener(short_bag, domain, topics=["/clock", "/joint_states"])
    try:
        rep = replay.replay(short_bag, replay.ReplayOptions(rate=0.2, clock_hz=200.0, progress=False,
                                                    wait_for_subscribers=1, wait_timeout=20.0,
                                                    domain_id=domain,
                                                    topics=["joint_states"]))
        lis.drain(timeout=2.0, quiet=0.3)
    finally:
        lis.close()
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock
    stamps = [node_support.stamp_ns(deserialize_message(b, Clock).clock) for b in lis.got["/clock"]]
    assert "/clock" not in rep.published and rep.clock_published >= 2, rep
    assert len(stamps) >= 2, f"only {len(stamps)} /clock messages received"
    assert stamps == sorted(stamps), "the player's clock went backwards"
    assert all(bag.start_ns <= s <= bag.end_ns + 10**9 for s in stamps), \
        f"/clock not in the bag's time: {stamps[:3]} vs start {bag.start_ns}"


def _replay_proc(args, domain):
    return subprocess.Popen(EXE + ["replay", *args, "--domain-id", str(domain)], env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_cli_start_paused_resumes_on_sigusr1(short_bag):
    domain = 82
    lis = bag_listener(short_bag, domain)
    proc = _replay_proc([short_bag, "--start-paused", "--wait-for-subscribers", "1",
                         "--rate", "10"], domain)
    try:
        lis.drain(timeout=3.0, quiet=3.0)       # an observation window, not synchronisation
        held = lis.total
        proc.send_signal(signal.SIGUSR1)
        want = bag_sequences(short_bag)
        lis.drain(lambda: lis.total >= sum(len(v) for v in want.values()))
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        lis.close()
    assert held == 0, f"{held} messages arrived while paused"
    assert proc.returncode == 0, err
    for t, seq in want.items():
        if t == "/clock" and playback_qos(t, open_bag(short_bag).topics[t].qos)[0][
                "reliability"] == "best_effort":     # between processes: may drop under load
            got = set(lis.got[t])
            kept = [m for m in seq if any(m + bytes(k) in got for k in range(4))]
            assert len(kept) == len(lis.got[t]) and kept, f"/clock: not a subsequence of the bag"
            continue
        assert unpadded(lis.got[t], seq) == seq, f"{t} after resume"


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)],
                         ids=["SIGINT", "SIGTERM"])
def test_cli_signal_ends_a_loop_cleanly(short_bag, sig, code):
    domain = 83 if sig == signal.SIGINT else 60
    lis = bag_listener(short_bag, domain, topics=["/joint_states"])
    proc = _replay_proc([short_bag, "--loop", "--topics", "joint_states",
                         "--wait-for-subscribers", "1", "--json"], domain)
    try:
        lis.drain(lambda: lis.total >= 10)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        lis.close()
    assert proc.returncode == code, err
    rep = json.loads(out)
    assert rep["state"] == "stopped" and rep["signal"] == sig.name, rep
    assert "Traceback" not in err, err


def test_cli_progress_line_and_summary(short_bag):
    r = subprocess.run(EXE + ["replay", short_bag, "--rate", "10", "--progress",
                              "--domain-id", "61"], env=ENV, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    assert "replay [" in r.stderr and "\x1b[K" in r.stderr, f"no progress line: {r.stderr!r}"
    n = open_bag(short_bag).message_count
    assert r.stdout.startswith(f"replay: done: {n} messages"), r.stdout


# -- bad inputs ------------------------------------------------------------------------------
def _bad_inputs(tmp):
    notmcap = os.path.join(tmp, "x.mcap")
    with open(notmcap, "w") as f:
        f.write("hello")
    return [
        ("missing", [os.path.join(tmp, "nope.mcap")], "no such file"),
        ("not_mcap", [notmcap], "not an MCAP file"),
        ("rate_zero", ["{bag}", "--rate", "0"], "--rate"),
        ("rate_text", ["{bag}", "--rate", "fast"], "--rate"),
        ("unknown_topic", ["{bag}", "--topics", "/nope"], "no such topic"),
        ("remap_form", ["{bag}", "--remap", "joint_states"], "FROM:=TO"),
        ("offset_beyond", ["{bag}", "--start-offset", "1000"], "beyond"),
        ("clock_twice", ["{bag}", "--clock", "--topics", "/clock"], "--clock"),
        ("check_with_loop", ["{bag}", "--check-controller", "--loop"], "do not apply"),
        ("law_choice", ["{bag}", "--check-controller", "--law", "magic"], "--law"),
        ("bad_gain", ["{bag}", "--check-controller", "--a", "-1"], "impulse_gain_a"),
        ("params_without_check", ["{bag}", "--a", "100"], "--check-controller"),
        ("domain", ["{bag}", "--domain-id", "999"], "domain"),
    ]


@pytest.mark.parametrize("case", range(13), ids=[c[0] for c in _bad_inputs("/tmp")])
def test_bad_inputs_exit_2_with_one_line(short_bag, tmp_path, case):
    name, args, needle = _bad_inputs(str(tmp_path))[case]
    args = [a.replace("{bag}", short_bag) for a in args]
    if "--domain-id" not in args:
        args += ["--domain-id", "84"]
    r = subprocess.run(EXE + ["replay", *args], env=ENV, capture_output=True, text=True,
                       timeout=60)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, f"{name}: exit {r.returncode}, stderr {r.stderr!r}"
    assert len(lines) == 1 and needle in lines[0], f"{name}: {r.stderr!r}"


# -- controller regression -------------------------------------------------------------------
@pytest.mark.parametrize("which,domain", [("linear_exact_bag", 85), ("paper_bag", 86),
                                          ("cubic_exact_bag", 87)],
                         ids=["linear_exact", "paper_falls", "cubic_exact"])
def test_check_controller_reproduces_the_recorded_commands(request, which, domain):
    path = request.getfixturevalue(which)
    rep = replay.check_controller(path, {}, domain_id=domain)
    n_start = sum(1 for t, _ty, _l, _p, d in iter_messages(open_bag(path))
                  if t == "/hip_torque_cmd")
    assert rep.state == "equal" and rep.differences == 0, replay.format_check(rep)
    assert rep.torque_checked == n_start and rep.impulse_checked >= 1, replay.format_check(rep)
    assert rep.parameter_source["torque_law"] == "bag", rep.parameter_source


def test_check_controller_reports_a_different_law(cubic_exact_bag):
    rep = replay.check_controller(cubic_exact_bag, {"torque_law": "measured"}, domain_id=88)
    fd = rep.first_difference
    assert rep.state == "differ" and rep.exit_code == 1, replay.format_check(rep)
    assert fd["step"] == 0 and fd["topic"] == "hip_torque_cmd", fd
    assert fd["recorded"]["value"] != fd["replayed"]["value"], fd
    assert fd["recorded"]["stamp_ns"] == fd["replayed"]["stamp_ns"], fd


def test_cli_check_controller_exit_codes_and_json(linear_exact_bag):
    same = subprocess.run(EXE + ["replay", linear_exact_bag, "--check-controller",
                                 "--domain-id", "89", "--json"],
                          env=ENV, capture_output=True, text=True, timeout=120)
    assert same.returncode == 0, same.stdout + same.stderr
    assert json.loads(same.stdout)["equal"] is True
    diff = subprocess.run(EXE + ["replay", linear_exact_bag, "--check-controller", "--a", "118",
                                 "--domain-id", "89"],
                          env=ENV, capture_output=True, text=True, timeout=120)
    assert diff.returncode == 1, diff.stdout + diff.stderr
    assert "first difference: step 0 heel_impulse_cmd" in diff.stdout, diff.stdout
    assert "impulse_gain_a=118" in diff.stdout, diff.stdout


REFERENCE_BAGS = sorted((Path(__file__).resolve().parents[2] / "bags").glob("*.mcap"))


@pytest.mark.parametrize("bag", REFERENCE_BAGS, ids=[b.name for b in REFERENCE_BAGS])
def test_controller_regression_on_the_reference_bags(bag):
    """The committed bags of bags/: a live controller issues exactly the recorded commands."""
    i = REFERENCE_BAGS.index(bag)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    r = subprocess.run([sys.executable, "-m", "biped_sim.app.cli", "replay", str(bag),
                        "--check-controller", "--json", "--domain-id", str(105 + i)],
                       capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, (r.returncode, r.stderr[-2000:])
    rep = json.loads(r.stdout)
    assert rep["equal"] is True and rep["torque_checked"] >= rep["steps"] - 1 > 0, rep
