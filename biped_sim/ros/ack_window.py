"""The recorder's acknowledgement window, as the simulator keeps it (no rclpy import here).

Every writer of the stack is reliable keep_last (``msg_configs/topics.yaml``): it never blocks
on a reader and drops its oldest sample when its history of ``depth`` samples is full. The
recorder must still lose nothing, so it publishes on ``_biped/recorder_ack`` how many it has
taken of each stream in :data:`WINDOWED` (the simulator's bundles, the controller's two
commands), and the simulator never has more than ``window = depth / 2`` of a stream
outstanding (published by it, or for the commands received by it, and not yet taken by the
recorder). What the recorder has taken it has received, so every sample it has not
received is still in the writer's history and reliable delivery repairs any loss from there.

The simulator sends the recorder its bundled topics in bundles (:mod:`biped_sim.ros.bundle`),
so the window counts bundles (and the commands); ``RESERVE`` is the most bundles the simulator
publishes between two checks of :meth:`AckWindow.open` (one a swing sample, when it fills a
bundle; at the end of a swing, the heel strike's and the burst's; at the next step start, one
when full and the step start's), so ``sent - acked`` never exceeds the window.

Before step 0 the simulator waits for an acknowledgement that says ``hearing`` (1): the recorder
has matched every publisher of every topic it records. A received acknowledgement proves the
recorder's writer has matched the simulator's reader; ``hearing`` proves the recorder's readers
have matched the simulator's (and the controller's) writers. The graph on either side shows
only its own half of each match, and discovery is not symmetric: in CI the simulator heard the
recorder's ``_biped/recorder_ack`` publisher while the recorder's writer had not yet matched the
simulator's reader, so the acknowledgements of step 0 went nowhere and the window went stale.
"""
from __future__ import annotations

from typing import Iterable, Mapping, NamedTuple, Optional

from biped_sim.bag import contract

#: what the window counts: the simulator's bundles for the recorder (``_biped/record``, the
#: bundled topics' messages) as published, the controller's commands as received
WINDOWED = (contract.RECORD_BUNDLE, contract.HIP_TORQUE_CMD, contract.HEEL_IMPULSE_CMD)
RESERVE = 4
#: the least staleness timeout: the window uses max(command_timeout, this). A recorder writes
#: to disk and drains between spins; on a loaded machine (a stress run of the suite) it went
#: 3 s without a turn while a controller answered in time, so a short command_timeout ended
#: the walk as "no acknowledgement" (the scenario that tests the controller's timeout)
MIN_TIMEOUT_S = 10.0


class AckWindow:
    """Counts sent against acknowledged per topic; open while every topic has room.

    Parameters
    ----------
    windows : mapping topic -> window
        The topics under the window and the window of each (messages).
    timeout : float
        Wall seconds without an acknowledgement, while messages are outstanding, after which
        the recorder counts as dead or unreachable (:meth:`stale`).
    """

    def __init__(self, windows: Mapping[str, int], timeout: float):
        bad = {t: w for t, w in windows.items() if w <= RESERVE}
        if bad:
            raise ValueError(f"acknowledgement windows {bad} are too small; accepted: > {RESERVE}")
        self.windows = dict(windows)
        self.timeout = float(timeout)
        self.sent = {t: 0 for t in windows}
        self.acked = {t: 0 for t in windows}
        self.last_heard: Optional[float] = None
        self.closed = False
        #: an acknowledgement said the recorder hears every publisher it records (latched)
        self.hearing = False
        self.blocked_since: Optional[float] = None

    def count(self, topic: str, n: int = 1) -> None:
        if topic in self.sent:
            self.sent[topic] += n

    def start(self, now: float) -> None:
        """The walk begins: the staleness clock starts (the recorder was matched)."""
        self.last_heard = now

    def ack(self, ack: "Ack", now: float) -> None:
        """A ``_biped/recorder_ack`` message: counts taken per topic (unknown topics ignored)."""
        for t, n in ack.counts.items():
            if t in self.acked:
                self.acked[t] = max(self.acked[t], int(n))
        self.closed = self.closed or ack.closed
        self.hearing = self.hearing or ack.hearing
        self.last_heard = now

    def outstanding(self) -> dict[str, int]:
        return {t: self.sent[t] - self.acked[t] for t in self.sent}

    def open(self) -> bool:
        """Room for the next sample on every topic (``sent - acked <= window - RESERVE``)."""
        return all(self.sent[t] - self.acked[t] <= w - RESERVE for t, w in self.windows.items())

    def all_taken(self) -> bool:
        return all(self.acked[t] >= self.sent[t] for t in self.sent)

    def stale(self, now: float) -> bool:
        """Messages outstanding and no acknowledgement for ``timeout`` seconds."""
        if self.last_heard is None or self.all_taken():
            return False
        return now - self.last_heard > self.timeout


class Ack(NamedTuple):
    """A parsed ``_biped/recorder_ack``: messages taken per topic and the two flags."""
    counts: dict[str, int]
    closed: bool = False
    hearing: bool = False


def ack_labels(topics: Iterable[str]) -> list[str]:
    """The labels of a ``_biped/recorder_ack`` message: the topics, then the closed and hearing flags."""
    return list(topics) + [contract.ACK_CLOSED, contract.ACK_HEARING]


def parse_ack(msg) -> Ack:
    """A ``_biped/recorder_ack`` message (``std_msgs/Int64MultiArray``: the topics and the flags
    named in ``layout.dim[0].label``, :func:`ack_labels`) -> :class:`Ack`."""
    label = msg.layout.dim[0].label if msg.layout.dim else ""
    names = label.split(",") if label else []
    values = dict(zip(names, (int(v) for v in msg.data)))
    closed = bool(values.pop(contract.ACK_CLOSED, 0))
    hearing = bool(values.pop(contract.ACK_HEARING, 0))
    return Ack(values, closed, hearing)
