"""Benchmark of the bag reader: messages/s of :func:`biped_sim.bag.reader.iter_messages` against
the raw ``mcap`` reader on the same file (``python scripts/bench_bag.py``)."""
from __future__ import annotations

import os
import sys
from typing import Optional

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from biped_sim.bag.qos import qos_profiles_yaml  # noqa: E402
from biped_sim.bag.reader import iter_messages, open_bag  # noqa: E402
from biped_sim.bag.writer import BagWriter  # noqa: E402

# -- benchmark -------------------------------------------------------------------------------

def bench(n: int = 300_000, path: Optional[str] = None) -> dict:
    """Messages per second: the raw ``mcap`` reader against :func:`iter_messages`.

    Writes a bag of ``n`` small (JointState-sized, 64-byte) messages on two topics, then reads it
    back both ways in file order in the same process. Prints and returns the rates and the ratio.
    """
    import tempfile
    import time

    from mcap.reader import make_reader

    tmp = None
    if path is None:
        tmp = tempfile.TemporaryDirectory()
        path = os.path.join(tmp.name, "bench.mcap")
    try:
        qos = qos_profiles_yaml([dict(history="keep_last", depth=10, reliability="reliable",
                                      durability="volatile")])
        t0 = time.perf_counter()
        with BagWriter(path) as w:
            a = w.add_topic("joint_states", "sensor_msgs/msg/JointState",
                            offered_qos_profiles=qos, type_hash="")
            b = w.add_topic("/clock", "rosgraph_msgs/msg/Clock", offered_qos_profiles=qos,
                            type_hash="")
            for i in range(n):
                w.write(a if i % 2 else b, i.to_bytes(8, "little") * 8, i, i)
        t_write = time.perf_counter() - t0

        def raw() -> int:
            with open(path, "rb") as f:
                return sum(len(m.data) for _s, _c, m in
                           make_reader(f).iter_messages(log_time_order=False))

        def ours() -> int:
            return sum(len(m[4]) for m in iter_messages(open_bag(path)))

        rates = {}
        for name, fn in (("mcap_raw", raw), ("iter_messages", ours)):
            best = float("inf")
            for _ in range(3):
                t0 = time.perf_counter()
                total = fn()
                best = min(best, time.perf_counter() - t0)
            assert total == 64 * n, (name, total)
            rates[name] = n / best
        out = dict(messages=n, write_rate=n / t_write, **{f"{k}_rate": v for k, v in rates.items()},
                   ours_over_raw_time=rates["mcap_raw"] / rates["iter_messages"])
        print(f"{n} messages: write {out['write_rate']:,.0f} msg/s; read: mcap raw reader "
              f"{rates['mcap_raw']:,.0f} msg/s, iter_messages {rates['iter_messages']:,.0f} msg/s "
              f"(iter_messages takes {out['ours_over_raw_time']:.2f}x the raw time)")
        return out
    finally:
        if tmp is not None:
            tmp.cleanup()


if __name__ == "__main__":  # pragma: no cover
    bench()

