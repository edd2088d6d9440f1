"""``biped-walk replay``: play a bag back on live topics (``ros2 bag play``), or check a controller.

Replay
------
Streams the bag (one chunk in memory at a time, :func:`biped_sim.bag.reader.iter_messages`) and
publishes every message's serialized CDR bytes unchanged on its topic, at the recorded timing:
the message with log time ``t`` goes out at wall time ``t0 + (t - t_start) / rate`` (plus the
time spent paused), ``t_start`` being the bag's start plus ``--start-offset``. Messages are
played in file order (our recorder writes in log-time order, as rosbag2 does).

The publisher QoS of a topic comes from its channel's ``offered_qos_profiles``: as rosbag2's
``Rosbag2QoS::adapt_offer_to_recorded_offers``, the recorded profile when all recorded
publishers offered the same compatibility policies (reliability, durability, deadline,
liveliness), else rosbag2's default offer (reliable, volatile, keep_last 10). History and depth:
the recorded ones when the bag knows them; a graph-discovered profile has ``history: unknown,
depth: 0`` (DDS does not propagate them), and then the history and depth of the topic in
``msg_configs/topics.yaml`` are used (keep_all: a publish waits for a slow reliable reader
instead of dropping; rosbag2 would use keep_last 10, and a keep_last writer drops samples a
reader has not acknowledged yet, which at a high ``--rate`` we measured), or keep_last 10 for
a topic that is not in the contract.

Delivery: the bytes published are the recorded bytes. A subscriber in another process may
receive up to 3 more zero bytes: Fast DDS pads a serialized payload to a multiple of 4 on the
wire (within one process the bytes arrive as published). Reliable topics lose nothing; a
best-effort one (an old bag's ``/clock``) can drop samples under load.

Options (as ``ros2 bag play``): ``--rate``, ``--topics``/``--exclude-topics`` (names with or
without the leading ``/``), ``--remap FROM:=TO`` (ROS remapping rules, applied by rcl),
``--loop``, ``--start-offset S`` and ``--playback-duration D`` (bag seconds; the window
``[start + S, start + S + D]``, replayed each loop), ``--delay D`` (wall seconds before each
pass), ``--start-paused``, ``--clock [HZ]``, plus ``--wait-for-subscribers N`` (rosbag2 does not
wait; this makes tests deterministic).

``--clock [HZ]`` (default 40 Hz as rosbag2) publishes ``/clock`` (best effort, depth 1) at HZ
wall-clock, with the player's position in the bag's time (log time: for our bags the wall
time at recording, since the recorder logs receive times), also while paused. rosbag2 would in
addition play the recorded ``/clock`` as a normal topic, so a node would see two interleaved
time sources; here the recorded ``/clock`` is left out when ``--clock`` is given (the summary
says so), and naming ``/clock`` in ``--topics`` together with ``--clock`` is refused. Without
``--clock`` the recorded ``/clock`` (the simulator's sim time) is played like any topic, which
is what a ``use_sim_time`` node usually wants from our bags.

Pause control: ``--start-paused`` starts paused; SIGUSR1 toggles pause/resume at any time
(``kill -USR1 PID``), and on a terminal so does Enter on stdin. Bag time does not advance
while paused. SIGINT/SIGTERM end cleanly (exit 130/143) after the reliable publishers'
outstanding messages are acknowledged (at most 2 s).

Controller regression (``--check-controller``)
---------------------------------------------
Runs a :class:`biped_controller.controller_node.ControllerNode` in this process (own Context
and domain) with the parameters of the bag's ``biped_walker/parameters`` record (the table
flags given on the command line override them), and replays the plant side of the bag into
it in lockstep: every ``/clock`` and ``joint_states`` message in order; after a step-start
``joint_states`` (empty effort) it waits for the controller's ``hip_torque_cmd``, after a
``heel_strike`` for its ``heel_impulse_cmd``. Each reply's CDR bytes are compared with the
recorded reply to the same request (the next recorded message of that topic): the computation
is deterministic, so equal means bitwise equal. Every step is checked (the states fed in are
the recorded ones, so one difference does not propagate); the report names the first
differing step with both values. Exit 0 all equal, 1 a difference (or a missing reply),
2 a bad bag or flag.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Optional, Sequence

from biped_sim.bag import contract
from biped_sim.bag.format import BagError
from biped_sim.bag.qos import playback_qos
from biped_sim.bag.walk import recorded_parameters
from biped_sim.bag.reader import iter_messages, open_bag
from biped_sim.app.cliutil import ProgressLine, domain_from_env, number
from biped_sim.model.params import WalkerParams, check_value, coerce, range_text, spec

NS = 1_000_000_000
DEFAULT_CLOCK_HZ = 40.0          # rosbag2's --clock default
PLANT_TOPICS = ("/" + contract.JOINT_STATES, contract.CLOCK, "/" + contract.HEEL_STRIKE)
NODE_NAME = "biped_replay"

EXAMPLES = """examples:
  biped-walk replay bags/walk.mcap                       # as recorded, in real time
  biped-walk replay bags/walk.mcap --rate 0.1 --topics joint_states walker_markers --loop
  biped-walk replay bags/walk.mcap --remap joint_states:=/replayed/joint_states
  biped-walk replay bags/walk.mcap --start-paused        # then: kill -USR1 PID (or Enter)
  biped-walk replay bags/walk.mcap --clock 100 --exclude-topics diagnostics
  biped-walk replay bags/walk.mcap --check-controller              # same commands? exit 0/1
  biped-walk replay bags/cubic.mcap --check-controller --law measured --json"""


class ReplayError(Exception):
    """A bad replay input (bag, flag, topic): one line for the user (exit 2)."""


def qos_profile(d: dict[str, Any]):
    """An rclpy QoSProfile from a :func:`playback_qos` dict."""
    from rclpy.duration import Duration
    from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                           ReliabilityPolicy)
    kw: dict[str, Any] = dict(
        history=HistoryPolicy.KEEP_ALL if d["history"] == "keep_all" else HistoryPolicy.KEEP_LAST,
        depth=max(int(d["depth"]), 1),
        reliability=ReliabilityPolicy[d["reliability"].upper()],
        durability=DurabilityPolicy[d["durability"].upper()])
    liv = d.get("liveliness", "system_default")
    if liv in ("automatic", "manual_by_topic"):
        kw["liveliness"] = LivelinessPolicy[liv.upper()]
    for key, attr in (("deadline_ns", "deadline"), ("lifespan_ns", "lifespan"),
                      ("liveliness_lease_duration_ns", "liveliness_lease_duration")):
        if d.get(key):
            kw[attr] = Duration(nanoseconds=int(d[key]))
    return QoSProfile(**kw)


# -- options ---------------------------------------------------------------------------------
@dataclass
class ReplayOptions:
    rate: float = 1.0
    topics: Optional[list[str]] = None
    exclude_topics: list[str] = field(default_factory=list)
    remap: list[str] = field(default_factory=list)
    loop: bool = False
    start_offset: float = 0.0
    playback_duration: Optional[float] = None
    delay: float = 0.0
    clock_hz: Optional[float] = None
    start_paused: bool = False
    wait_for_subscribers: int = 0
    wait_timeout: Optional[float] = None     # wall s; None = until stopped
    domain_id: int = 0
    progress: Optional[bool] = None
    ack_timeout: float = 2.0


def _abs(topic: str) -> str:
    return topic if topic.startswith("/") else "/" + topic


def select_topics(bag, opts: ReplayOptions) -> list[str]:
    """The bag topics to play; ReplayError for a name the bag does not hold."""
    names = list(bag.topics)
    known = ", ".join(sorted(names))
    for flag, given in (("--topics", opts.topics or []), ("--exclude-topics", opts.exclude_topics)):
        for t in given:
            if _abs(t) not in bag.topics:
                raise ReplayError(f"{flag} {t}: the bag has no such topic; it holds: {known}")
    chosen = [t for t in names if opts.topics is None or t in {_abs(x) for x in opts.topics}]
    chosen = [t for t in chosen if t not in {_abs(x) for x in opts.exclude_topics}]
    if opts.clock_hz is not None:
        if opts.topics is not None and contract.CLOCK in {_abs(x) for x in opts.topics}:
            raise ReplayError("--clock publishes its own /clock; do not also name the recorded "
                              "/clock in --topics (choose one time source)")
        chosen = [t for t in chosen if t != contract.CLOCK]
    if not chosen:
        raise ReplayError("nothing to play: the topic selection is empty; the bag holds: "
                          + known)
    return chosen


# -- pacing and control ----------------------------------------------------------------------
class Pacer:
    """Bag time <-> wall time at ``rate``, with pauses (time stands still while paused)."""

    def __init__(self, rate: float, clock=time.monotonic):
        self.rate = rate
        self.clock = clock
        self.bag_ref = 0
        self.wall_ref = clock()
        self.paused_at: Optional[float] = None

    def start(self, bag_ref_ns: int, paused: bool = False) -> None:
        self.bag_ref = bag_ref_ns
        self.wall_ref = self.clock()
        self.paused_at = self.wall_ref if paused else None

    @property
    def paused(self) -> bool:
        return self.paused_at is not None

    def toggle(self) -> None:
        now = self.clock()
        if self.paused_at is None:
            self.paused_at = now
        else:
            self.wall_ref += now - self.paused_at
            self.paused_at = None

    def wall_for(self, bag_ns: int) -> float:
        """Wall time (``clock()``) at which the message of bag time ``bag_ns`` is due."""
        return self.wall_ref + (bag_ns - self.bag_ref) / NS / self.rate

    def bag_now(self) -> int:
        now = self.paused_at if self.paused_at is not None else self.clock()
        return self.bag_ref + int(round((now - self.wall_ref) * self.rate * NS))


class Controls:
    """SIGINT/SIGTERM -> stop; SIGUSR1 (and Enter on a terminal) -> pause/resume toggle."""

    def __init__(self) -> None:
        self.signal: Optional[str] = None
        self._toggles = 0
        self._lock = threading.Lock()

    def __bool__(self) -> bool:
        return self.signal is not None

    def request_toggle(self) -> None:
        with self._lock:
            self._toggles += 1

    def take_toggles(self) -> int:
        with self._lock:
            n, self._toggles = self._toggles, 0
        return n

    def install(self, stdin_toggle: bool = False) -> "Controls":
        def stop(signum, _frame):
            self.signal = signal.Signals(signum).name

        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, stop)
        if hasattr(signal, "SIGUSR1"):
            signal.signal(signal.SIGUSR1, lambda *_: self.request_toggle())
        if stdin_toggle:
            def reader():
                for _line in sys.stdin:
                    self.request_toggle()
            threading.Thread(target=reader, name="replay-stdin", daemon=True).start()
        return self


# -- report ----------------------------------------------------------------------------------
@dataclass
class ReplayReport:
    bag: str
    state: str = "not started"          # done, stopped
    published: dict[str, int] = field(default_factory=dict)
    topic_names: dict[str, str] = field(default_factory=dict)   # bag topic -> live name
    qos: dict[str, dict] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    loops: int = 0
    clock_published: int = 0
    wall_s: float = 0.0
    play_wall_s: float = 0.0            # from the first to the last message, summed over passes
    bag_window_s: float = 0.0           # bag seconds played per pass
    lateness_mean_s: float = 0.0        # publish wall time minus due time
    lateness_max_s: float = 0.0
    signal: Optional[str] = None

    @property
    def total(self) -> int:
        return sum(self.published.values())

    @property
    def exit_code(self) -> int:
        if self.signal:
            return 130 if self.signal == "SIGINT" else 143
        return 0

    def to_json(self) -> dict[str, Any]:
        return dict(bag=self.bag, state=self.state, published=self.published,
                    messages=self.total, topic_names=self.topic_names, qos=self.qos,
                    notes=self.notes, loops=self.loops, clock_published=self.clock_published,
                    wall_s=self.wall_s, play_wall_s=self.play_wall_s,
                    bag_window_s=self.bag_window_s,
                    messages_per_s=(self.total / self.play_wall_s if self.play_wall_s > 0
                                    else None),
                    lateness_mean_s=self.lateness_mean_s, lateness_max_s=self.lateness_max_s,
                    signal=self.signal)


def format_report(r: ReplayReport) -> str:
    rate = f", {r.total / r.play_wall_s:,.0f} msg/s" if r.play_wall_s > 0 else ""
    lines = [f"replay: {r.state}: {r.total} messages from {r.bag} in {r.wall_s:.2f} s wall"
             f"{rate}, {r.loops} pass(es) of {r.bag_window_s:.3f} bag s; lateness mean "
             f"{r.lateness_mean_s * 1e3:.3f} ms, max {r.lateness_max_s * 1e3:.3f} ms"]
    for t, n in r.published.items():
        live = r.topic_names.get(t, t)
        lines.append(f"  {t:<20} {n:>8}" + (f"  -> {live}" if live != t else ""))
    if r.clock_published:
        lines.append(f"  /clock (--clock)     {r.clock_published:>8}")
    lines += [f"note: {n}" for n in r.notes]
    return "\n".join(lines)


class _Progress(ProgressLine):
    def __init__(self, total_s: float, enabled: bool):
        super().__init__(enabled)
        self.total_s = max(total_s, 1e-9)

    def update(self, pos_s: float, n: int, paused: bool, waiting: str = "",
               force: bool = False) -> None:
        if not self.due(force):
            return
        state = waiting or ("[paused: SIGUSR1 or Enter resumes]" if paused else "")
        self.show(f"replay [{self.bar(pos_s / self.total_s)}] {pos_s:8.3f}/{self.total_s:.3f} s  "
                  f"{n} msgs {state}", force=True)


def _ros_args(remap: Sequence[str]) -> list[str]:
    args: list[str] = []
    for rule in remap:
        args += ["-r", rule]
    return ["--ros-args", *args] if args else []


def check_remap(rule: str) -> str:
    src, sep, dst = rule.partition(":=")
    if not sep or not src or not dst or ":=" in dst:
        raise ReplayError(f"--remap {rule!r}: expected FROM:=TO, e.g. joint_states:=/other/js")
    return rule


def replay(path: str, opts: ReplayOptions, *, controls: Optional[Controls] = None,
           on_publish: Optional[Callable[[str, int, bytes], None]] = None) -> ReplayReport:
    """Play the bag at ``path`` (see the module docstring); ``on_publish(topic, log_ns, data)``
    is called after each publish (tests). Raises BagError / ReplayError for bad inputs."""
    bag = open_bag(path)
    for rule in opts.remap:
        check_remap(rule)
    topics = select_topics(bag, opts)
    start_ns = bag.start_ns + int(round(opts.start_offset * NS))
    if opts.start_offset > 0 and start_ns > bag.end_ns:
        raise ReplayError(f"--start-offset {opts.start_offset:g}: beyond the bag's duration "
                          f"{bag.duration_ns / NS:.6f} s")
    end_ns = None if opts.playback_duration is None else (
        start_ns + int(round(opts.playback_duration * NS)))
    window_end = bag.end_ns if end_ns is None else min(end_ns, bag.end_ns)

    from biped_sim.ros import node_support
    import rclpy
    from rclpy.duration import Duration

    controls = controls if controls is not None else Controls()
    report = ReplayReport(bag=path, bag_window_s=max(window_end - start_ns, 0) / NS)
    t_begin = time.monotonic()
    try:
        ctx = node_support.init_context(_ros_args(opts.remap), opts.domain_id)
    except Exception as exc:       # rcl refuses a remap rule it cannot parse
        raise ReplayError(f"--remap {' '.join(opts.remap)}: not accepted by rcl "
                          f"({str(exc).splitlines()[0]})") from None
    node = None
    progress = _Progress(report.bag_window_s,
                         sys.stderr.isatty() if opts.progress is None else opts.progress)
    try:
        from rclpy.node import Node
        node = Node(NODE_NAME, context=ctx)
        pubs = {}
        for t in topics:
            info = bag.topics[t]
            d, note = playback_qos(t, info.qos)
            if note:
                report.notes.append(f"{t}: {note}")
            pubs[t] = node.create_publisher(node_support.msg_class(info.type), t, qos_profile(d))
            report.qos[t] = d
            report.topic_names[t] = pubs[t].topic_name
            report.published[t] = 0
        clock_pub = None
        if opts.clock_hz is not None:
            from rosgraph_msgs.msg import Clock
            clock_pub = node.create_publisher(Clock, contract.CLOCK, node_support.qos(contract.CLOCK))
            clock_msg = Clock()
            if contract.CLOCK in bag.topics:
                report.notes.append("the recorded /clock is not played: --clock publishes the "
                                    "player's own /clock")
        pacer = Pacer(opts.rate)
        paused = opts.start_paused
        next_clock = time.monotonic()
        period = 1.0 / opts.clock_hz if opts.clock_hz else None

        def tick() -> None:
            nonlocal next_clock
            n = controls.take_toggles()
            if n % 2:
                pacer.toggle()
            if clock_pub is not None:
                now = time.monotonic()
                if now >= next_clock:
                    node_support.set_stamp(clock_msg.clock, max(pacer.bag_now(), 0))
                    clock_pub.publish(clock_msg)
                    report.clock_published += 1
                    next_clock = max(next_clock + period, now)

        def sleep_until(target: float) -> bool:
            """Wait for wall time ``target`` (moved by pauses); False when stopped."""
            while True:
                tick()
                if controls:
                    return False
                now = time.monotonic()
                if pacer.paused:
                    time.sleep(min(0.02, period or 0.02))
                    progress.update((pacer.bag_now() - start_ns) / NS, report.total, True)
                    continue
                due = pacer.wall_for(target)
                if now >= due:
                    return True
                remaining = due - now
                if period is not None:
                    remaining = min(remaining, max(next_clock - now, 0.0) + 1e-4)
                if remaining > 0.002:
                    time.sleep(min(remaining - 0.001, 0.05))

        # wait for subscribers (not rosbag2's default; deterministic tests)
        if opts.wait_for_subscribers > 0:
            t_give_up = (None if opts.wait_timeout is None
                         else time.monotonic() + opts.wait_timeout)
            while not controls and any(p.get_subscription_count() < opts.wait_for_subscribers
                                       for p in pubs.values()):
                if t_give_up is not None and time.monotonic() > t_give_up:
                    short = [t for t, p in pubs.items()
                             if p.get_subscription_count() < opts.wait_for_subscribers]
                    raise ReplayError(f"--wait-for-subscribers {opts.wait_for_subscribers}: "
                                      f"not reached in {opts.wait_timeout:g} s on "
                                      + ", ".join(short))
                progress.update(0.0, 0, False, f"[waiting for {opts.wait_for_subscribers} "
                                "subscriber(s) on every topic]")
                tick()
                time.sleep(0.01)
        late_sum, late_n, late_max = 0.0, 0, 0.0
        n_topics = list(topics)
        while not controls:
            if opts.delay > 0:
                t_end = time.monotonic() + opts.delay
                while not controls and time.monotonic() < t_end:
                    tick()
                    time.sleep(min(0.02, max(t_end - time.monotonic(), 0.0)))
            if controls:
                break
            pacer.start(start_ns, paused=paused)
            paused = False
            if pacer.paused:
                progress.update(0.0, report.total, True, force=True)
            first_wall = last_wall = None
            for topic, _type, log, _pub, data in iter_messages(bag, n_topics):
                if log < start_ns:
                    continue
                if end_ns is not None and log > end_ns:
                    break
                if not sleep_until(log):
                    break
                now = time.monotonic()
                late = now - pacer.wall_for(log)
                late_sum += late
                late_n += 1
                late_max = max(late_max, late)
                pubs[topic].publish(data)
                if first_wall is None:
                    first_wall = now
                last_wall = now
                report.published[topic] += 1
                if on_publish is not None:
                    on_publish(topic, log, data)
                if late_n % 64 == 0:
                    progress.update((log - start_ns) / NS, report.total, False)
            if first_wall is not None:
                report.play_wall_s += last_wall - first_wall
            if controls:
                break
            report.loops += 1
            if not opts.loop:
                break
        progress.update(report.bag_window_s if not controls else
                        (pacer.bag_now() - start_ns) / NS, report.total, False, force=True)
        report.signal = controls.signal
        report.state = "stopped" if controls else "done"
        if late_n:
            report.lateness_mean_s, report.lateness_max_s = late_sum / late_n, late_max
        for t, p in pubs.items():       # let late reliable samples reach their readers
            if report.qos[t]["reliability"] == "reliable":
                p.wait_for_all_acked(Duration(seconds=opts.ack_timeout))
    finally:
        progress.done()
        report.wall_s = time.monotonic() - t_begin
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return report


# -- controller regression -------------------------------------------------------------------
@dataclass
class CheckReport:
    bag: str
    state: str = "not started"       # equal, differ, error, stopped
    parameters: dict[str, Any] = field(default_factory=dict)
    parameter_source: dict[str, str] = field(default_factory=dict)
    steps: int = 0
    torque_checked: int = 0
    impulse_checked: int = 0
    differences: int = 0
    first_difference: Optional[dict[str, Any]] = None
    notes: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    signal: Optional[str] = None

    @property
    def exit_code(self) -> int:
        if self.signal:
            return 130 if self.signal == "SIGINT" else 143
        return 0 if self.state == "equal" else 1

    def to_json(self) -> dict[str, Any]:
        return dict(bag=self.bag, state=self.state, equal=self.state == "equal",
                    parameters=self.parameters, parameter_source=self.parameter_source,
                    steps=self.steps, torque_checked=self.torque_checked,
                    impulse_checked=self.impulse_checked, differences=self.differences,
                    first_difference=self.first_difference, notes=self.notes,
                    wall_s=self.wall_s, signal=self.signal)


def format_check(r: CheckReport) -> str:
    law = r.parameters.get("torque_law", "?")
    head = {"equal": "equal", "differ": "DIFFERENT", "error": "ERROR",
            "stopped": "stopped"}.get(r.state, r.state)
    lines = [f"check-controller: {head}: {r.torque_checked} torque and {r.impulse_checked} "
             f"impulse commands compared over {r.steps} steps of {r.bag} (law {law}, "
             f"{r.wall_s:.2f} s)"]
    if r.differences:
        lines.append(f"  {r.differences} command(s) differ")
    fd = r.first_difference
    if fd:
        lines.append(f"  first difference: step {fd['step']} {fd['topic']} (stamp "
                     f"{fd['stamp_ns']} ns): recorded {fd['recorded']}, replayed "
                     f"{fd['replayed']}")
    overridden = [k for k, s in r.parameter_source.items() if s == "command line"]
    if overridden:
        lines.append("  overridden: " + ", ".join(f"{k}={r.parameters[k]}" for k in overridden))
    lines += [f"  note: {n}" for n in r.notes]
    return "\n".join(lines)


def _describe(topic: str, data: Optional[bytes]) -> Any:
    """The value of a command for the report: the number, its float.hex, the stamp."""
    if data is None:
        return None
    from rclpy.serialization import deserialize_message
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import JointState
    try:
        if topic.endswith(contract.HIP_TORQUE_CMD):
            m = deserialize_message(data, JointState)
            v = float(m.effort[0]) if len(m.effort) else None
        else:
            m = deserialize_message(data, Vector3Stamped)
            v = float(m.vector.x)
    except Exception as exc:  # a damaged recorded message
        return {"undecodable": str(exc).splitlines()[0]}
    stamp = int(m.header.stamp.sec) * NS + int(m.header.stamp.nanosec)
    return {"value": v, "hex": v.hex() if v is not None else None, "stamp_ns": stamp}


def check_controller(path: str, overrides: dict[str, Any], *, domain_id: int = 0,
                     reply_timeout: float = 10.0, discovery_timeout: float = 15.0,
                     controls: Optional[Controls] = None) -> CheckReport:
    """Replay the plant side of ``path`` into a live ControllerNode in lockstep; compare."""
    bag = open_bag(path)
    from biped_controller.controller_node import FIELDS
    missing = [t for t in PLANT_TOPICS if t not in bag.topics and t != contract.CLOCK]
    if missing:
        raise ReplayError(f"{path}: no {', '.join(missing)} topic: not a bag of `biped-walk run` "
                          "(--check-controller needs the plant side)")
    report = CheckReport(bag=path)
    recorded = recorded_parameters(bag)
    if not recorded:
        report.notes.append("the bag has no biped_walker/parameters record: table defaults")
    values: dict[str, Any] = {}
    for k in FIELDS:
        if k in overrides:
            values[k], report.parameter_source[k] = overrides[k], "command line"
        elif k in recorded:
            values[k], report.parameter_source[k] = recorded[k], "bag"
        else:
            values[k], report.parameter_source[k] = spec(k)["default"], "default"
    try:
        for k, v in values.items():
            values[k] = coerce(k, v)
            check_value(k, values[k])
        WalkerParams.from_mapping({k: v for k, v in values.items() if k != "integrator_step"})
    except ValueError as exc:
        raise ReplayError(f"controller parameters: {exc}") from None
    report.parameters = dict(values)

    from biped_sim.ros import node_support
    import rclpy
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.serialization import deserialize_message
    from biped_controller.controller_node import ControllerNode
    from geometry_msgs.msg import Vector3Stamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    controls = controls if controls is not None else Controls()
    t0 = time.monotonic()
    ctx = node_support.init_context([], domain_id)
    nodes = []
    try:
        ctl = ControllerNode(context=ctx, parameter_overrides=(
            [Parameter(k, value=v) for k, v in values.items()]
            + [Parameter("use_sim_time", value=True)]))
        nodes.append(ctl)
        drv = Node("biped_replay_check", context=ctx)
        nodes.append(drv)
        pub = {"/" + contract.JOINT_STATES: drv.create_publisher(JointState, contract.JOINT_STATES,
                                                          node_support.qos(contract.JOINT_STATES)),
               "/" + contract.HEEL_STRIKE: drv.create_publisher(JointState, contract.HEEL_STRIKE,
                                                         node_support.qos(contract.HEEL_STRIKE)),
               contract.CLOCK: drv.create_publisher(Clock, contract.CLOCK, node_support.qos(contract.CLOCK))}
        replies = {contract.HIP_TORQUE_CMD: deque(), contract.HEEL_IMPULSE_CMD: deque()}
        subs = [drv.create_subscription(JointState, contract.HIP_TORQUE_CMD,
                                        lambda m: replies[contract.HIP_TORQUE_CMD].append(m),
                                        node_support.qos(contract.HIP_TORQUE_CMD), raw=True),
                drv.create_subscription(Vector3Stamped, contract.HEEL_IMPULSE_CMD,
                                        lambda m: replies[contract.HEEL_IMPULSE_CMD].append(m),
                                        node_support.qos(contract.HEEL_IMPULSE_CMD), raw=True)]
        ex = node_support.make_executor(ctx)
        for n in nodes:
            ex.add_node(n)
        matched = node_support.spin_until(
            ex, lambda: all(pub[t].get_subscription_count() >= 1 for t in
                            ("/" + contract.JOINT_STATES, "/" + contract.HEEL_STRIKE))
            and all(s.get_publisher_count() >= 1 for s in subs),
            controls, timeout=discovery_timeout, poll=0.02)
        if not matched:
            report.signal = controls.signal
            report.state = "stopped" if controls else "error"
            if not controls:
                report.notes.append(f"the controller was not discovered in "
                                    f"{discovery_timeout:g} s")
            return report
        recorded_cmds = {t: iter_messages(bag, ["/" + t]) for t in replies}
        rec_ended = {t: False for t in replies}

        def next_recorded(topic: str) -> Optional[bytes]:
            if rec_ended[topic]:
                return None
            for _t, _ty, _log, _pub, data in recorded_cmds[topic]:
                return data
            rec_ended[topic] = True
            return None

        def exchange(topic: str, step: int, stamp_ns: int) -> bool:
            """Wait for the reply on ``topic``, compare with the recorded one; False = stop."""
            q = replies[topic]
            if not node_support.spin_until(ex, lambda: bool(q), controls, timeout=reply_timeout,
                                poll=0.05):
                if controls:
                    return False
                got = None
            else:
                got = bytes(q.popleft())
            rec = next_recorded(topic)
            if rec is None and got is not None:
                report.notes.append(f"step {step} {topic}: the bag has no recorded reply "
                                    "(the run ended before it was recorded): not compared")
                return True
            if topic == contract.HIP_TORQUE_CMD:
                report.torque_checked += 1
            else:
                report.impulse_checked += 1
            if got == rec:
                return True
            report.differences += 1
            if report.first_difference is None:
                report.first_difference = dict(
                    step=step, topic=topic, stamp_ns=stamp_ns,
                    recorded=_describe(topic, rec),
                    replayed=(_describe(topic, got) if got is not None else
                              f"no reply within {reply_timeout:g} s"))
            return got is not None

        step = -1
        ok = True
        for topic, _ty, _log, _pub, data in iter_messages(bag, list(PLANT_TOPICS)):
            if controls:
                break
            pub[topic].publish(data)
            if topic == contract.CLOCK:
                continue
            m = deserialize_message(data, JointState)
            stamp = int(m.header.stamp.sec) * NS + int(m.header.stamp.nanosec)
            if topic == "/" + contract.JOINT_STATES:
                if len(m.effort) != 0:
                    continue                       # a swing sample: no reply expected
                step += 1
                ok = exchange(contract.HIP_TORQUE_CMD, step, stamp)
            else:
                ok = exchange(contract.HEEL_IMPULSE_CMD, max(step, 0), stamp)
            if not ok:
                break
        report.steps = step + 1
        extra = {t: sum(1 for _ in recorded_cmds[t]) for t in replies if not rec_ended[t]}
        extra = {t: n for t, n in extra.items() if n}
        if extra:
            report.notes.append("recorded commands with no request in the bag: "
                                + ", ".join(f"{t} {n}" for t, n in extra.items()))
        report.signal = controls.signal
        if controls:
            report.state = "stopped"
        elif not ok or report.differences:
            report.state = "differ"
        elif report.torque_checked == 0:
            report.state = "error"
            report.notes.append("no step start in the bag: nothing was compared")
        else:
            report.state = "equal"
    finally:
        report.wall_s = time.monotonic() - t0
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return report


# -- CLI -------------------------------------------------------------------------------------
