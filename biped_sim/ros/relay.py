"""The public relay: the walk's topics for every reader that is not one of the stack's nodes.

A foreign reader (``ros2 topic echo``, a visualisation bridge, a user's logger) that is slow or
is SIGKILLed costs the writer that serves it, in the thread that publishes. Measured on the
single-writer design (README "The public relay keeps every foreign reader off the walk's
thread"): a reader
sleeping 20 ms per message cut the walk to 73 % of its rate, and a SIGKILLed one stalled it for
10 s or more per send, because Fast DDS blocks in the dead reader's shared-memory port and
rclpy's ``publish`` holds the GIL meanwhile. So every topic marked ``relayed`` in
``msg_configs/topics.yaml`` has two writers (:func:`biped_sim.bag.contract.internal_name`), in
the node that publishes it (the simulator; the controller for its two commands):

- the walk's own, on hidden names, published by the walk's thread, read by the stack's nodes
  only: the simulator's in bundles for the recorder (``_biped/record``, under the
  acknowledgement window: :mod:`biped_sim.ros.bundle`) and ``_biped/heel_strike`` for the
  controller, the controller's on ``_biped/<topic>`` for the simulator and the recorder;
- the public one, on the contract's name, published by a C thread (``_relay.c``) that takes no
  GIL: the walk's thread only queues the message's CDR bytes. Its writers belong to a node
  (:func:`~biped_sim.bag.contract.relay_node`: ``biped_simulator_public``,
  ``biped_controller_public``) on a context, and so a DDS participant, of their own: a send that
  crawls through a dead reader's shared-memory port then holds only that participant's
  transport, never the one the walk's own writers send to the recorder and the controller by.
  The thread sends in bursts (it waits :data:`GATHER_S` after a wake-up) under ``SCHED_BATCH``,
  so neither it nor the readers it wakes preempt the walk for every message; a question goes
  out at once, without the gather, while a foreign controller is there to answer it
  (:attr:`PublicRelay.prompt`). Its queue holds
  :data:`CAPACITY` messages; when a stuck send lets it fill, the oldest is dropped, as a
  keep_last writer drops for a reader that does not keep up (counted, in the node's final
  status). The simulator hands it each bundle it sends the recorder whole
  (:meth:`PublicRelay.offer_bundle`: the records are parsed and routed in C, one call per
  bundle, not one per message).
- at most ``rate`` messages a second of each of the simulator's sample streams
  (:data:`~biped_sim.bag.contract.SAMPLE_STREAMS`: ``joint_states``, ``/clock``,
  ``walker_markers``; ``relay_rate`` in :class:`~biped_sim.model.params.RunSettings`, 500 by
  default, 0 is no limit), a token bucket of :func:`burst_for` messages per writer: a paced
  tick's samples go out whole, a faster stream is thinned evenly, and what is left out is
  counted (``relay_limited`` in the final status). Unpaced, the walk makes about 25,000
  ``joint_states`` a second; a foreign reader costs the walk per message it is sent (the
  relay's send, and the reader's own threads on the same two cores), and no display or
  ``ros2 topic echo`` uses more than a few hundred a second. A step start is never left out
  (the question a foreign controller answers: :meth:`PublicRelay.offer_bundle`), and the
  per-step topics (heel strikes, summaries, commands, statuses) have no limit. The walk's own
  nodes and the bag get every message.

A public writer no foreign node subscribes to costs nothing: its count is read at every step
start (:meth:`PublicRelay.refresh`), and a topic without a foreign subscriber is not queued. A reader that
matches mid-step gets the messages from the next step start on.
"""
from __future__ import annotations

import ctypes
import math
import time
from typing import Iterable, Optional

from biped_sim.bag import contract
from biped_sim.ros import bundle, node_support

#: messages the relay's queue holds before it drops the oldest (about 40 steps of the paper's
#: walk: a stuck send loses foreign readers at most this much, and memory stays bounded)
CAPACITY = 4096
#: s the relay waits after a wake-up before it sends, so that a burst goes out together
#: (one wake-up of a reader's listener per burst); the latency this adds for foreign readers.
#: 10 ms cut a slow reader's wake-ups about 3 times, but not measurably its cost to the walk
#: (README "The slow reader within one walk"), and its bursts beat against the Foxglove
#: bridge's 100 Hz poll (fewer live frames: a stress run failed test_foxglove's bound), so it
#: stays 1 ms. A question a foreign controller answers does not wait for it
#: (:attr:`PublicRelay.prompt`, :class:`ForeignWriters`)
GATHER_S = 0.001
#: s an unnamed matched reader of a topic some of the stack's nodes read on both names waits
#: before it counts as foreign: our own nodes are named well within it (so they never get
#: copies they drop, and a bag's relay counts stay 0 without a foreign reader); a reader that
#: stays unnamed then gets the copies from the next step start
NAME_GRACE_S = 5.0
#: s :meth:`PublicRelay.close` waits for the thread to send what is queued
CLOSE_TIMEOUT_S = 1.0
#: s of a writer's rate its token bucket holds: a burst faster than the rate, up to this much of
#: it, goes out whole (a paced tick's samples, also one late by up to this much), a steady
#: stream above the rate is thinned evenly
BURST_S = 0.2


def names_settled(names: list[str], matched: int, since: float, now: float) -> bool:
    """Has the graph told all it will about a topic's matched peers? It names every peer it
    lists and lists as many as are matched, or :data:`NAME_GRACE_S` passed since the matched
    count changed (node names come later than the match): until then it is asked again."""
    return (node_support.UNKNOWN_NODE not in names and len(names) == matched) \
        or now - since > NAME_GRACE_S


def burst_for(rate: int) -> int:
    """The token bucket's size for ``rate`` messages/s (:data:`BURST_S` of it, at least 1)."""
    return max(1, math.ceil(rate * BURST_S))


def _load():
    """The compiled module; a clear error when it was not built."""
    try:
        from biped_sim.ros import _relay
    except ImportError as exc:
        raise node_support.SetupError(f"biped_sim/ros/_relay.c is not built ({exc}): run `make "
                                      "venv` (or `pip install -e .`), which compiles it") from None
    return _relay


def rcl_publish_serialized_address() -> int:
    """The address of ``rcl_publish_serialized_message`` in the ``librcl.so`` rclpy loaded."""
    with open("/proc/self/maps", encoding="utf-8", errors="replace") as maps:
        paths = {line.split()[-1] for line in maps if line.rstrip().endswith("/librcl.so")}
    if not paths:
        raise RuntimeError("librcl.so is not loaded: import rclpy before the relay")
    lib = ctypes.CDLL(sorted(paths)[0])
    return ctypes.cast(lib.rcl_publish_serialized_message, ctypes.c_void_p).value


class PublicRelay:
    """The public writers of ``topics`` beside ``node`` (same domain and namespace, a context
    of their own) and the thread that feeds them."""

    def __init__(self, node, topics: Iterable[str], *, readers_of_both: Iterable[str] = (),
                 capacity: int = CAPACITY, gather_s: float = GATHER_S, rate: int = 0,
                 limited: Iterable[str] = ()):
        import rclpy
        self._ctx = node_support.init_context([], node.context.get_domain_id())
        try:
            self.node = rclpy.create_node(contract.relay_node(node.get_name()),
                                          namespace=node.get_namespace(),
                                          context=self._ctx, enable_rosout=False,
                                          start_parameter_services=False)
            # the name as the walk's node resolves it: its namespace and remaps apply
            self.pubs = {t: self.node.create_publisher(
                             node_support.msg_class(contract.topic(t).type), node.resolve_topic_name(t),
                             node_support.qos(t), event_callbacks=node_support.NO_PUB_EVENTS)
                         for t in topics}
            self._address = {t: p.handle.pointer for t, p in self.pubs.items()}
            self._thread = _load().Relay(rcl_publish_serialized_address(), capacity, gather_s, True)
            for t in limited:
                self._thread.limit(self._address[t])
        except BaseException:
            node_support.teardown(self._ctx, [getattr(self, "node", None)])
            raise
        self._live: dict[str, bool] = dict.fromkeys(self.pubs, False)
        #: the bundle's topic index of each relayed bundled topic (offer_bundle routes them)
        self._index = {t: i for i, t in enumerate(bundle.BUNDLED) if t in self.pubs}
        self._bundled_live = False
        #: the stack's nodes that read these topics on both names (not foreign readers)
        self._ours = frozenset(readers_of_both)
        self._matched: dict[str, int] = dict.fromkeys(self.pubs, 0)
        self._since: dict[str, float] = dict.fromkeys(self.pubs, 0.0)     # the count changed
        self._named: dict[str, tuple[int, int, bool]] = dict.fromkeys(self.pubs, (0, 0, True))
        self._put = self._thread.put
        #: a question (offer_bundle's) goes out at once, without the gather: a foreign controller
        #: waits for it (the simulator sets it at every step start)
        self.prompt = False
        self.rate = 0                           # messages/s of each limited writer (0: no limit)
        self.set_rate(rate)
        self.closed = False

    def refresh(self) -> None:
        """Read which public writers have a foreign subscriber (at every step start). The
        nodes in ``readers_of_both`` (the simulator and the recorder read the commands on both
        names, for a foreign controller) do not count: they take the walk's own copy and would
        drop this one. With them, a matched reader the graph cannot name yet (the node names
        come later than the match) counts after :data:`NAME_GRACE_S`, and the graph is asked
        when a writer's matched count changed and while a reader is unnamed."""
        if not self._ours:
            self.set_live({t: p.get_subscription_count() > 0 for t, p in self.pubs.items()})
            return
        now = time.monotonic()
        live = {}
        for t, p in self.pubs.items():
            n = p.get_subscription_count()
            changed = n != self._matched[t]
            if changed:
                self._matched[t], self._since[t] = n, now
            ours, foreign, settled = self._named[t]
            if changed or not settled:
                names = [i.node_name for i in self.node.get_subscriptions_info_by_topic(p.topic_name)]
                unknown = names.count(node_support.UNKNOWN_NODE)
                ours = sum(x in self._ours for x in names)
                foreign = len(names) - ours - unknown
                settled = names_settled(names, n, self._since[t], now)
                self._named[t] = (ours, foreign, settled)
            # a matched reader the names do not account for counts after the grace
            live[t] = foreign > 0 or (n > ours + foreign and now - self._since[t] > NAME_GRACE_S)
        self.set_live(live)

    def set_live(self, live: dict[str, bool]) -> None:
        """Which public writers have a foreign reader: only theirs are queued (by
        :meth:`offer`, and the bundled topics by :meth:`offer_bundle`)."""
        for t, on in live.items():
            if on != self._live[t] and t in self._index:
                self._thread.route(self._index[t], self._address[t] if on else 0)
            self._live[t] = on
        self._bundled_live = any(self._live[t] for t in self._index)

    def offer(self, topic: str, data: bytes) -> None:
        """Queue ``data`` (CDR bytes) for the public writer of ``topic``, if anyone reads it."""
        if self._live[topic]:
            self._put(self._address[topic], data)

    def set_rate(self, rate: int) -> None:
        """At most ``rate`` messages/s of each limited topic from now on (0: no limit)."""
        self._thread.set_rate(int(rate), burst_for(rate))
        self.rate = int(rate)

    def offer_bundle(self, data: bytes, question: Optional[str] = None) -> None:
        """Queue the records of a bundle (:mod:`biped_sim.ros.bundle`, the bytes sent to the
        recorder) whose topics have a foreign reader: one call per bundle, the records parsed
        and queued in C. ``question``: the bundle's last record is a message of this topic
        that a controller answers (a step start, a heel strike), and it goes out whatever the
        rate: a foreign controller never misses a question; with :attr:`prompt`, at once."""
        if self._bundled_live:
            self._thread.put_bundle(data, self._index.get(question, -1), self.prompt)

    def stats(self) -> dict:
        """sent, dropped (the queue was full, or out of memory), limited (over the rate),
        failed (rcl refused), queued, busy_s, prompted (gathers cut short or skipped for a
        prompt question), gathering (1: the thread is waiting one out)."""
        return self._thread.stats()

    def close(self, timeout: float = CLOSE_TIMEOUT_S) -> Optional[str]:
        """Send what is queued, end the thread, then its node and context. A thread still
        inside a send after ``timeout`` (a dead reader's port) keeps its writers and their
        participant (never freed under it: they go with the process). Returns why, or None."""
        if self.closed:
            return None
        self.closed = True
        if self._thread.stop(timeout):
            node_support.teardown(self._ctx, [self.node])
            return None
        # never freed, not even at the interpreter's exit: rclpy would fini the publisher (and
        # the participant) under the thread still inside rcl_publish_serialized_message
        for obj in (self._ctx, self.node, *self.pubs.values()):
            ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))
        return (f"the public relay was still inside a send after {timeout:g} s (a foreign "
                f"reader's port, most likely a dead one); its {len(self.pubs)} writers are left "
                "to the process's exit")


class ForeignWriters:
    """Does a node other than the stack's relays write on ``sub``'s topic? The simulator asks
    it of the public ``hip_torque_cmd`` at every step start: such a writer is a foreign
    controller, which answers the public questions, so the relay then sends them without its
    gather (:attr:`PublicRelay.prompt`). Our controller's relay writes there too, and may be
    matched before the graph names it; so the graph is asked when the matched count changed
    and then while a writer is unnamed, for :data:`NAME_GRACE_S` at most, and only a named
    writer counts (one missed costs a foreign controller the gather's latency, one too many
    only the relay's wake-ups)."""

    def __init__(self, node, sub):
        self.node, self.sub = node, sub
        self.present = False
        self._count, self._since, self._settled = -1, 0.0, True

    def refresh(self) -> bool:
        n = self.sub.get_publisher_count()
        now = time.monotonic()
        if n != self._count:
            self._count, self._since, self._settled = n, now, False
        if not self._settled:
            names = [i.node_name for i in self.node.get_publishers_info_by_topic(self.sub.topic_name)]
            self.present = any(x not in contract.RELAY_NODES | {node_support.UNKNOWN_NODE}
                               for x in names)
            self._settled = names_settled(names, n, self._since, now)
        return self.present


class RelayOwner:
    """A node with a public relay (``self.relay``, made last in its ``__init__``): its
    ``destroy_node`` ends the relay first (which sends what it has queued), then the node."""

    relay: Optional[PublicRelay] = None         # None: the node's __init__ failed before it

    def relay_stats(self) -> dict:
        """The final status' counts of the public copies: relay_sent, relay_dropped (the queue
        was full), relay_limited (over the relay's rate), relay_prompted (gathers cut short
        or skipped for a question, while a foreign controller was there)."""
        if self.relay is None:
            return {}
        stats = self.relay.stats()
        return {"relay_sent": stats["sent"], "relay_dropped": stats["dropped"],
                "relay_limited": stats["limited"], "relay_prompted": stats["prompted"]}

    def destroy_node(self):
        why = self.relay.close() if self.relay is not None else None
        if why:
            self.get_logger().warn(why)
        return super().destroy_node()
