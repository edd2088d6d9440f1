"""The ROS side of ``biped-walk replay``: a bag played back on live topics (``ros2 bag play``).

Playback
--------
Streams the bag (one chunk in memory at a time, :func:`biped_sim.bag.reader.iter_messages`) and
publishes every message's serialized CDR bytes unchanged on its topic, at the recorded timing:
the message with log time ``t`` goes out at wall time ``t0 + (t - t_start) / rate`` (plus the
time spent paused), ``t_start`` being the bag's start plus ``--start-offset``. Messages are
played in file order (our recorder writes in log-time order, as rosbag2 does).

QoS
---
The publisher QoS of a topic comes from its channel's ``offered_qos_profiles``
(:func:`biped_sim.bag.qos.playback_qos`): as rosbag2's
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

The player's /clock (``--clock [HZ]``)
--------------------------------------
``/clock`` (the contract's QoS of ``/clock``) at HZ wall-clock, carrying the player's position
in the bag's time (log time: for our bags the wall time at recording, since the recorder logs
receive times), also while paused. The position never leaves the played window
``[start + S, min(start + S + D, end)]``: before a pass has started (waiting for subscribers,
``--delay``) it is the window's start, during a pass it is the pacer's bag time clamped to the
window. rosbag2 would in addition play the recorded ``/clock`` as a normal topic, so a node
would see two interleaved time sources; here the recorded ``/clock`` is left out when a clock
rate is given (the report's notes say so), and naming ``/clock`` in the topics together with it
is refused. Without it the recorded ``/clock`` (the simulator's sim time) is played like any
topic, which is what a ``use_sim_time`` node usually wants from our bags.

Control
-------
:class:`~biped_sim.bag.playback.Controls`: SIGUSR1 toggles pause/resume at any time (``kill
-USR1 PID``), and on a terminal so does Enter on stdin; bag time does not advance while
paused. SIGINT/SIGTERM end cleanly (exit 130/143) after the reliable publishers' outstanding
messages are acknowledged (at most ``ack_timeout`` s). Progress is the caller's to show:
:func:`play` calls ``on_progress(pos_s, messages, paused, waiting, force)``.

The rclpy-free parts (options, report, topic selection, window, pacer, controls, ReplayError)
are :mod:`biped_sim.bag.playback`, so that a bad input is refused before rclpy is imported;
this module holds the node and its publishers.
"""
from __future__ import annotations

import time
from typing import Any, Optional

from biped_sim.bag import contract
from biped_sim.bag.playback import (Controls, Pacer, ProgressCallback, PublishCallback,
                                    ReplayError, ReplayOptions, ReplayReport, no_progress,
                                    plan, ros_args)
from biped_sim.bag.qos import playback_qos
from biped_sim.bag.reader import Bag, iter_messages
from biped_sim.model.units import NS_PER_S
from biped_sim.ros import node_support

# rclpy after node_support, which prepares the environment rclpy reads
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)
from rosgraph_msgs.msg import Clock

NODE_NAME = "biped_replay"


def qos_profile(d: dict[str, Any]) -> QoSProfile:
    """An rclpy QoSProfile from a :func:`biped_sim.bag.qos.playback_qos` dict."""
    kw: dict[str, Any] = dict(
        history=HistoryPolicy.KEEP_ALL if d["history"] == "keep_all" else HistoryPolicy.KEEP_LAST,
        depth=max(int(d["depth"]), 1),
        reliability=ReliabilityPolicy[d["reliability"].upper()],
        durability=DurabilityPolicy[d["durability"].upper()])
    liveliness = d.get("liveliness", "system_default")
    if liveliness in ("automatic", "manual_by_topic"):
        kw["liveliness"] = LivelinessPolicy[liveliness.upper()]
    for key, attr in (("deadline_ns", "deadline"), ("lifespan_ns", "lifespan"),
                      ("liveliness_lease_duration_ns", "liveliness_lease_duration")):
        if d.get(key):
            kw[attr] = Duration(nanoseconds=int(d[key]))
    return QoSProfile(**kw)


# -- the player ------------------------------------------------------------------------------
class Player:
    """One playback of ``bag``: a node with one publisher per played topic (and ``/clock``).

    Build it, then :meth:`run` once; see the module docstring for what is published when.
    Raises ReplayError for a bad selection, window or remapping rule. ``on_progress`` (an
    attribute too, so that a caller can size its display from :attr:`window` first) and
    ``on_publish`` are as in :func:`play`.
    """

    def __init__(self, bag: Bag, opts: ReplayOptions, *, controls: Optional[Controls] = None,
                 on_publish: Optional[PublishCallback] = None,
                 on_progress: Optional[ProgressCallback] = None) -> None:
        self.bag, self.opts = bag, opts
        self.topics, self.window = plan(bag, opts)
        self.controls = controls if controls is not None else Controls()
        self.on_publish = on_publish
        self.on_progress: ProgressCallback = on_progress or no_progress
        self.report = ReplayReport(bag=bag.path, bag_window_s=self.window.seconds)
        self.pacer = Pacer(opts.rate)
        self.in_pass = False                 # a pass has started: the pacer holds its time
        self.period = 1.0 / opts.clock_hz if opts.clock_hz else None
        self.next_clock = time.monotonic()
        self.late_sum, self.late_n, self.late_max = 0.0, 0, 0.0
        self.node: Optional[Node] = None
        self.pubs: dict[str, Any] = {}
        self.clock_pub = None
        self.clock_msg = Clock()

    # -- setup ---------------------------------------------------------------------------
    def _create_publishers(self) -> None:
        for t in self.topics:
            info = self.bag.topics[t]
            d, note = playback_qos(t, info.qos)
            if note:
                self.report.notes.append(f"{t}: {note}")
            self.pubs[t] = self.node.create_publisher(node_support.msg_class(info.type), t,
                                                      qos_profile(d), event_callbacks=node_support.NO_PUB_EVENTS)
            self.report.qos[t] = d
            self.report.topic_names[t] = self.pubs[t].topic_name
            self.report.published[t] = 0
        if self.opts.clock_hz is not None:
            self.clock_pub = self.node.create_publisher(Clock, contract.CLOCK,
                                                        node_support.qos(contract.CLOCK), event_callbacks=node_support.NO_PUB_EVENTS)
            if contract.CLOCK in self.bag.topics:
                self.report.notes.append("the recorded /clock is not played: --clock publishes "
                                         "the player's own /clock")

    # -- time ------------------------------------------------------------------------------
    def position(self) -> int:
        """The player's bag time (ns), always inside the window: its start before a pass."""
        if not self.in_pass:
            return self.window.start_ns
        return min(max(self.pacer.bag_now(), self.window.start_ns), self.window.last_ns)

    def tick(self) -> None:
        """Apply pause toggles; publish ``/clock`` when due."""
        if self.controls.take_toggles() % 2:
            self.pacer.toggle()
        if self.clock_pub is None:
            return
        now = time.monotonic()
        if now >= self.next_clock:
            node_support.set_stamp(self.clock_msg.clock, self.position())
            self.clock_pub.publish(self.clock_msg)
            self.report.clock_published += 1
            self.next_clock = max(self.next_clock + self.period, now)

    def _pos_s(self) -> float:
        return (self.position() - self.window.start_ns) / NS_PER_S

    def sleep_until(self, log_ns: int) -> bool:
        """Wait for the due time of bag time ``log_ns`` (moved by pauses); False when stopped."""
        while True:
            self.tick()
            if self.controls:
                return False
            now = time.monotonic()
            if self.pacer.paused:
                time.sleep(min(0.02, self.period or 0.02))
                self.on_progress(self._pos_s(), self.report.total, True, "", False)
                continue
            due = self.pacer.wall_for(log_ns)
            if now >= due:
                return True
            remaining = due - now
            if self.period is not None:
                remaining = min(remaining, max(self.next_clock - now, 0.0) + 1e-4)
            if remaining > 0.002:
                time.sleep(min(remaining - 0.001, 0.05))

    def _idle(self, seconds: float) -> None:
        """``seconds`` of wall time (``--delay``), ticking; returns early when stopped."""
        t_end = time.monotonic() + seconds
        while not self.controls and time.monotonic() < t_end:
            self.tick()
            time.sleep(min(0.02, max(t_end - time.monotonic(), 0.0)))

    def wait_for_subscribers(self) -> None:
        """Until every played topic has ``wait_for_subscribers`` subscribers (ReplayError when
        ``wait_timeout`` passes first); not rosbag2's behaviour, it makes tests deterministic."""
        n, timeout = self.opts.wait_for_subscribers, self.opts.wait_timeout
        if n <= 0:
            return
        t_give_up = None if timeout is None else time.monotonic() + timeout
        while not self.controls and any(p.get_subscription_count() < n
                                        for p in self.pubs.values()):
            if t_give_up is not None and time.monotonic() > t_give_up:
                short = [t for t, p in self.pubs.items() if p.get_subscription_count() < n]
                raise ReplayError(f"--wait-for-subscribers {n}: not reached in {timeout:g} s "
                                  "on " + ", ".join(short))
            self.on_progress(0.0, 0, False, f"[waiting for {n} subscriber(s) on every topic]",
                          False)
            self.tick()
            time.sleep(0.01)

    # -- playing ---------------------------------------------------------------------------
    def play_pass(self, paused: bool) -> None:
        """One pass over the window, each message at its due time (until stopped)."""
        start_ns, end_ns = self.window.start_ns, self.window.end_ns
        self.pacer.start(start_ns, paused=paused)
        self.in_pass = True
        if self.pacer.paused:
            self.on_progress(0.0, self.report.total, True, "", True)
        first_wall = last_wall = None
        for topic, _type, log, _pub, data in iter_messages(self.bag, list(self.topics)):
            if log < start_ns:
                continue
            if end_ns is not None and log > end_ns:
                break
            if not self.sleep_until(log):
                break
            now = time.monotonic()
            late = now - self.pacer.wall_for(log)
            self.late_sum += late
            self.late_n += 1
            self.late_max = max(self.late_max, late)
            self.pubs[topic].publish(data)
            if first_wall is None:
                first_wall = now
            last_wall = now
            self.report.published[topic] += 1
            if self.on_publish is not None:
                self.on_publish(topic, log, data)
            if self.late_n % 64 == 0:
                self.on_progress((log - start_ns) / NS_PER_S, self.report.total, False, "", False)
        if first_wall is not None:
            self.report.play_wall_s += last_wall - first_wall

    def _play(self) -> None:
        self._create_publishers()
        self.wait_for_subscribers()
        paused = self.opts.start_paused
        while not self.controls:
            self.in_pass = False             # /clock holds the window's start until the pass
            if self.opts.delay > 0:
                self._idle(self.opts.delay)
            if self.controls:
                break
            self.play_pass(paused)
            paused = False
            if self.controls:
                break
            self.report.loops += 1
            if not self.opts.loop:
                break
        report = self.report
        self.on_progress(report.bag_window_s if not self.controls else self._pos_s(),
                      report.total, False, "", True)
        report.signal = self.controls.signal
        report.state = "stopped" if self.controls else "done"
        if self.late_n:
            report.lateness_mean_s, report.lateness_max_s = (self.late_sum / self.late_n,
                                                             self.late_max)
        # let late reliable samples reach their readers
        node_support.wait_acked([p for t, p in self.pubs.items()
                                 if report.qos[t]["reliability"] == "reliable"],
                                self.opts.ack_timeout)

    def run(self) -> ReplayReport:
        """Play (see the module docstring); the report, also when stopped by a signal."""
        t_begin = time.monotonic()
        try:
            ctx = node_support.init_context(ros_args(self.opts.remap), self.opts.domain_id)
        except Exception as exc:       # rcl refuses a remap rule it cannot parse
            raise ReplayError(f"--remap {' '.join(self.opts.remap)}: not accepted by rcl "
                              f"({str(exc).splitlines()[0]})") from None
        try:
            self.node = Node(NODE_NAME, context=ctx)
            self._play()
        finally:
            self.report.wall_s = time.monotonic() - t_begin
            node_support.teardown(ctx, [self.node])
        return self.report


def play(bag: Bag, opts: ReplayOptions, *, controls: Optional[Controls] = None,
         on_publish: Optional[PublishCallback] = None,
         on_progress: Optional[ProgressCallback] = None) -> ReplayReport:
    """Play ``bag`` on live topics as ``opts`` says (the module docstring).

    Parameters
    ----------
    bag : Bag
        An open bag (:func:`biped_sim.bag.reader.open_bag`).
    opts : ReplayOptions
        What to play, how fast, on which domain.
    controls : Controls, optional
        Stop and pause requests (default: a fresh one with no handlers installed).
    on_publish : callable, optional
        ``on_publish(topic, log_ns, data)`` after each publish (tests).
    on_progress : callable, optional
        See :data:`ProgressCallback`.

    Raises
    ------
    ReplayError
        A bad selection, window, remapping rule, or ``--wait-for-subscribers`` not reached.
    """
    return Player(bag, opts, controls=controls, on_publish=on_publish,
                  on_progress=on_progress).run()
