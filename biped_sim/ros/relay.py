"""The public relay: the simulator's topics for every reader that is not one of the stack's nodes.

A foreign reader (``ros2 topic echo``, a visualisation bridge, a user's logger) that is slow or
is SIGKILLed costs the writer that serves it, in the thread that publishes. Measured on the
single-writer design (README "The public relay keeps every foreign reader off the walk's
thread"): a reader
sleeping 20 ms per message cut the walk to 73 % of its rate, and a SIGKILLed one stalled it for
10 s or more per send, because Fast DDS blocks in the dead reader's shared-memory port and
rclpy's ``publish`` holds the GIL meanwhile. So every topic marked ``relayed`` in
``msg_configs/topics.yaml`` has two writers (:func:`biped_sim.bag.contract.internal_name`):

- the walk's own, on the hidden name ``_biped/<topic>``, published by the walk's thread, read by
  the stack's nodes only (the recorder, under the acknowledgement window, and the controller);
- the public one, on the contract's name, published by a C thread (``_relay.c``) that takes no
  GIL: the walk's thread only queues the message's CDR bytes. Its writers belong to a node
  (``biped_simulator_public``) on a context, and so a DDS participant, of their own: a send that
  crawls through a dead reader's shared-memory port then holds only that participant's
  transport, never the one the walk's own writers send to the recorder and the controller by.
  The thread sends in bursts (it waits :data:`GATHER_S` after a wake-up) under ``SCHED_BATCH``, so neither it nor the readers it
  wakes preempt the walk for every message. Its queue holds :data:`CAPACITY` messages; when a
  stuck send lets it fill, the oldest is dropped, as a keep_last writer drops for a reader that
  does not keep up (counted, in the simulator's final status).

A public writer nobody subscribes to costs nothing: its count is read at every step start
(:meth:`PublicRelay.refresh`), and a topic without subscribers is not queued. A reader that
matches mid-step gets the messages from the next step start on.
"""
from __future__ import annotations

import ctypes
from typing import Iterable, Optional

from biped_sim.bag import contract
from biped_sim.ros import node_support

#: messages the relay's queue holds before it drops the oldest (about 40 steps of the paper's
#: walk: a stuck send loses foreign readers at most this much, and memory stays bounded)
CAPACITY = 4096
#: s the relay waits after a wake-up before it sends, so that a burst goes out together
#: (one wake-up of a reader's listener per burst); the latency this adds for foreign readers
GATHER_S = 0.001
#: s :meth:`PublicRelay.close` waits for the thread to send what is queued
CLOSE_TIMEOUT_S = 1.0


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

    def __init__(self, node, topics: Iterable[str], *, capacity: int = CAPACITY,
                 gather_s: float = GATHER_S):
        import rclpy
        self._ctx = node_support.init_context([], node.context.get_domain_id())
        try:
            self.node = rclpy.create_node(contract.RELAY_NODE, namespace=node.get_namespace(),
                                          context=self._ctx, enable_rosout=False,
                                          start_parameter_services=False)
            # the name as the walk's node resolves it: its namespace and remaps apply
            self.pubs = {t: self.node.create_publisher(
                             node_support.msg_class(contract.topic(t).type), node.resolve_topic_name(t),
                             node_support.qos(t), event_callbacks=node_support.NO_PUB_EVENTS)
                         for t in topics}
            self._address = {t: p.handle.pointer for t, p in self.pubs.items()}
            self._thread = _load().Relay(rcl_publish_serialized_address(), capacity, gather_s, True)
        except BaseException:
            node_support.teardown(self._ctx, [getattr(self, "node", None)])
            raise
        self._live: dict[str, bool] = dict.fromkeys(self.pubs, False)
        self._put = self._thread.put
        self.closed = False

    def refresh(self) -> None:
        """Read which public writers have subscribers (at every step start)."""
        for t, p in self.pubs.items():
            self._live[t] = p.get_subscription_count() > 0

    def offer(self, topic: str, data: bytes) -> None:
        """Queue ``data`` (CDR bytes) for the public writer of ``topic``, if anyone reads it."""
        if self._live[topic]:
            self._put(self._address[topic], data)

    def stats(self) -> dict:
        """sent, dropped (the queue was full), failed (rcl refused), queued, busy_s."""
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
