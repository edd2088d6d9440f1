#!/usr/bin/env python3
"""A foreign reader: another process subscribing to every public topic of the contract (every
topic `ros2 topic list` shows; the hidden `_biped/...` ones are the stack's own).

It stands for what a user attaches to a running walk (``ros2 topic echo``, a visualisation
bridge): a node the stack does not know about, reliable + keep_all by default (what
``ros2 topic echo --qos-reliability reliable --qos-history keep_all`` asks for). It can be slow
(``--sleep S`` in every callback), stall (``--stall``: subscribe, never take a message; or
``--stall-after N``: take N messages, then never again), or be SIGKILLed by whoever started it.
``--toggle ON,OFF`` attaches and detaches it by turns (subscriptions made for ON s, destroyed
for OFF s, starting detached), so that one walk can be timed with and without it
(``scripts/bench_attach.py``).

stdout: one JSON object per line, so a harness can wait for a condition instead of sleeping::

    {"event": "subscribed", "topics": [...], "qos": {...}, "pid": N}    subscriptions exist
    {"event": "matched", "topics": {"joint_states": 1, ...}}           matched writers changed
    {"event": "first", "topic": "joint_states"}                        first message taken
    {"event": "stalled", "received": {...}}                            --stall-after reached
    {"event": "on" | "off", "wall_ns": N}            --toggle: subscribed / unsubscribed at N
    {"event": "exit", "received": {...}, "matched": {...}, ...}        on SIGINT / SIGTERM

The domain id comes from ``ROS_DOMAIN_ID``; discovery defaults to LOCALHOST
(:func:`biped_sim.ros.node_support.init_context`). Fast DDS runs with its own defaults, not
the stack's profile (``--stack-profile`` for that), unless the environment names a profile.

Examples::

    ROS_DOMAIN_ID=80 python scripts/foreign_reader.py                      # keep_all, reliable
    ROS_DOMAIN_ID=80 python scripts/foreign_reader.py --sleep 0.02         # slow reader
    ROS_DOMAIN_ID=80 python scripts/foreign_reader.py --stall              # stops reading
    ROS_DOMAIN_ID=80 python scripts/foreign_reader.py --history keep_last --depth 10 --best-effort
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from biped_sim.bag import contract                      # noqa: E402
from biped_sim.ros import node_support                  # noqa: E402

#: the variables that name a Fast DDS profiles file (2.x, 3.x)
PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def emit(event: str, **fields) -> None:
    """One JSON line on stdout, flushed (a harness reads it while the reader runs)."""
    sys.stdout.write(json.dumps(dict(event=event, **fields)) + "\n")
    sys.stdout.flush()


def make_qos(args):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    # volatile matches volatile and transient_local writers alike (as ros2 topic echo)
    return QoSProfile(
        reliability=(ReliabilityPolicy.BEST_EFFORT if args.best_effort
                     else ReliabilityPolicy.RELIABLE),
        durability=DurabilityPolicy.VOLATILE,
        history=(HistoryPolicy.KEEP_LAST if args.history == "keep_last"
                 else HistoryPolicy.KEEP_ALL),
        depth=args.depth)


class ForeignReader:
    """The subscriptions and their counts (no node class of the stack: a stranger to it)."""

    def __init__(self, ctx, args, subscribe: bool = True):
        import rclpy
        self.args = args
        self.node = rclpy.create_node(args.name, context=ctx)
        # every topic `ros2 topic list` shows: the hidden ones (_biped/...) are the stack's own
        self.topics = [t for t in contract.topics()
                       if not t.name.startswith(contract.INTERNAL_NS + "/")]
        self.received: dict[str, int] = {t.name: 0 for t in self.topics}
        self.taken = 0
        self.stalled = False
        self.qos = make_qos(args)
        self.subs = {}
        if subscribe:
            self.subscribe()
        self.qos_text = dict(reliability=self.qos.reliability.name.lower(),
                             history=self.qos.history.name.lower(), depth=int(self.qos.depth))

    def subscribe(self) -> None:
        """A subscription to every public topic. With --toggle, without QoS event handlers:
        destroying a subscription that has them can deadlock in rmw_fastrtps (node_support's
        NO_SUB_EVENTS) and has crashed rclpy's EventsExecutor (rclpy#1644)."""
        events = node_support.NO_SUB_EVENTS if self.args.toggle else None
        for t in self.topics:
            self.subs[t.name] = self.node.create_subscription(
                node_support.msg_class(t.type), t.name, self._callback_for(t.name), self.qos,
                raw=self.args.raw, event_callbacks=events)

    def unsubscribe(self) -> None:
        """No subscription any more (the counts stay)."""
        for sub in self.subs.values():
            self.node.destroy_subscription(sub)
        self.subs = {}

    def _callback_for(self, name: str):
        def message_callback(_msg) -> None:
            if self.received[name] == 0:
                emit("first", topic=name)
            self.received[name] += 1
            self.taken += 1
            if self.args.sleep > 0:
                time.sleep(self.args.sleep)
        return message_callback

    def matched(self) -> dict[str, int]:
        """Matched writers per topic (DDS level; needs no spinning)."""
        return {name: int(sub.get_publisher_count()) for name, sub in self.subs.items()}


def loop(reader: ForeignReader, executor, stop, args) -> None:
    """Spin (or, stalled, only watch the graph) until a signal."""
    last: dict[str, int] = {}
    next_look = 0.0
    next_toggle = time.monotonic() + args.toggle[1] if args.toggle else math.inf
    while not stop:
        now = time.monotonic()
        if now >= next_toggle:
            on, wall_ns = not reader.subs, time.time_ns()   # the window begins with the change
            if on:
                reader.subscribe()
            else:
                reader.unsubscribe()
            emit("on" if on else "off", wall_ns=wall_ns)
            next_toggle = now + args.toggle[0 if on else 1]
        if now >= next_look:
            next_look = now + 0.02
            matched = reader.matched()
            if matched != last:
                emit("matched", topics=matched)
                last = matched
        if args.stall_after is not None and reader.taken >= args.stall_after and not reader.stalled:
            reader.stalled = True
            emit("stalled", received=dict(reader.received))
        if args.stall or reader.stalled:
            time.sleep(0.02)         # never takes a message again: the DDS reader fills up
        else:
            executor.spin_once(timeout_sec=0.02)


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--history", choices=("keep_all", "keep_last"), default="keep_all",
                   help="subscription history (default keep_all)")
    p.add_argument("--depth", type=int, default=10,
                   help="history depth for keep_last (default 10)")
    p.add_argument("--best-effort", action="store_true",
                   help="best-effort instead of reliable")
    p.add_argument("--sleep", type=float, default=0.0, metavar="SECONDS",
                   help="sleep this long in every callback (a slow reader)")
    p.add_argument("--stall", action="store_true",
                   help="subscribe, then never spin: a reader that takes no message")
    p.add_argument("--stall-after", type=int, default=None, metavar="N",
                   help="take N messages, then never spin again")
    p.add_argument("--raw", action="store_true",
                   help="take serialized bytes (no deserialization)")
    p.add_argument("--toggle", metavar="ON,OFF",
                   help="attach for ON s, detach for OFF s, by turns, starting detached")
    p.add_argument("--name", default="foreign_reader", help="node name (default foreign_reader)")
    p.add_argument("--stack-profile", action="store_true",
                   help="use the stack's Fast DDS profile (msg_configs/fastdds_profile.xml, set "
                        "by init_context) instead of Fast DDS's defaults, as a stranger has")
    args = p.parse_args(argv)
    if args.depth < 1:
        p.error("--depth must be >= 1")
    if args.sleep < 0:
        p.error("--sleep must be >= 0")
    if args.toggle is not None:
        given = args.toggle
        try:
            args.toggle = tuple(float(x) for x in given.split(","))
        except ValueError:
            args.toggle = ()
        if len(args.toggle) != 2 or not all(0 < x < 3600 for x in args.toggle):
            p.error(f"--toggle {given!r}: give ON,OFF in seconds, each in (0, 3600), e.g. 3,3")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    import rclpy
    from rclpy.experimental import EventsExecutor
    stop = node_support.StopFlag().install()
    if not args.stack_profile and not any(v in os.environ for v in PROFILE_VARS):
        # a stranger runs with Fast DDS's defaults: an empty FASTDDS_DEFAULT_PROFILES_FILE
        # (a name Fast DDS 2.14 does not read) makes setup_environment add no profile
        os.environ["FASTDDS_DEFAULT_PROFILES_FILE"] = ""
    ctx = node_support.init_context([], node_support.env_domain_id())
    reader = executor = None
    try:
        reader = ForeignReader(ctx, args, subscribe=not args.toggle)
        executor = EventsExecutor(context=ctx)
        executor.add_node(reader.node)
        emit("subscribed", topics=list(reader.subs), qos=reader.qos_text, pid=os.getpid(),
             domain_id=ctx.get_domain_id(),
             discovery=os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE"),
             profile=os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE") or None)
        loop(reader, executor, stop, args)
    finally:
        if reader is not None:
            emit("exit", received=dict(reader.received), matched=reader.matched(),
                 total=reader.taken, signal=stop.signal, stalled=bool(args.stall or reader.stalled))
            if executor is not None:
                executor.shutdown()
            reader.node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return 0


if __name__ == "__main__":
    sys.exit(main())
