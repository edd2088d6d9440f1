"""The recorder writes the bag in log-time order even when a message is taken after the
hold-back (seen under load in CI: /joint_states logged 0.18 ms before the message written
ahead of it): its log time is raised to the last written one and counted."""
from __future__ import annotations

import heapq
from types import SimpleNamespace

from biped_sim.ros.recorder_node import HOLDBACK_NS, RecorderNode


class _Writer:
    def __init__(self):
        self.rows = []

    def write(self, channel, data, log_ns, publish_ns):
        self.rows.append((channel, data, log_ns, publish_ns))


def _recorder():
    rec = SimpleNamespace(_held=[], _seq=0, _last_written=0, out_of_order=0, writer=_Writer(),
                          write_error=None, _channel=lambda topic: topic)
    rec._io = lambda write, *args: RecorderNode._io(rec, write, *args)
    rec._write_all = lambda due: RecorderNode._write_all(rec, due)
    return rec


def _hold(rec, recv, topic, src=None):
    heapq.heappush(rec._held, (recv, rec._seq, src or recv, topic, topic.encode()))
    rec._seq += 1


def test_held_messages_are_written_in_receive_order():
    rec = _recorder()
    for recv, topic in [(30, "c"), (10, "a"), (20, "b")]:
        _hold(rec, recv, topic)
    RecorderNode._write_held(rec, None)
    assert [r[2] for r in rec.writer.rows] == [10, 20, 30]
    assert rec.out_of_order == 0


def test_a_message_later_than_the_holdback_is_raised_not_written_backwards():
    rec = _recorder()
    t0 = 10 * HOLDBACK_NS
    _hold(rec, t0, "/diagnostics")
    RecorderNode._write_held(rec, t0)                  # written: older than the holdback
    _hold(rec, t0 - 177_533, "/joint_states", src=t0 - 500_000)   # taken too late
    _hold(rec, t0 + 5, "/clock")
    RecorderNode._write_held(rec, None)
    logs = [r[2] for r in rec.writer.rows]
    assert logs == [t0, t0, t0 + 5], logs
    assert rec.writer.rows[1][3] == t0 - 500_000, "the publish (source) time is kept"
    assert rec.out_of_order == 1
