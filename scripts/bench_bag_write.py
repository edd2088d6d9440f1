#!/usr/bin/env python3
"""BagWriter.write with its message appender against mcap's own ``Writer.add_message``,
side by side in one run (alternated ``--pairs`` times, medians): microseconds a message for
a walk's mix of message sizes (joint states, /clock, markers), zstd chunks of 1 MiB.

    .venv/bin/python scripts/bench_bag_write.py [--messages 145000] [--pairs 5]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from biped_sim.bag.writer import BagWriter  # noqa: E402

#: bytes of one CDR message on each of a walk's three busiest topics, and their share
MIX = ((96, 63), (16, 64), (2600, 13))


def one(path: str, fast: bool, n: int) -> float:
    w = BagWriter(path)
    if not fast:
        w._append = None
    chans = [(w.add_topic(f"/t{i}", "rosgraph_msgs/msg/Clock", offered_qos_profiles="",
                          type_hash=""), bytes(size), share) for i, (size, share) in enumerate(MIX)]
    plan = [(cid, data) for cid, data, share in chans for _ in range(share)]
    t0 = time.perf_counter()
    for i in range(n):
        cid, data = plan[i % len(plan)]
        w.write(cid, data, 1_000 + i, 1_000 + i)
    w.close()
    return (time.perf_counter() - t0) / n * 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=145_000, help="per run (default: 1000 steps)")
    ap.add_argument("--pairs", type=int, default=5)
    args = ap.parse_args()
    lib, fast = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.pairs):
            lib.append(one(os.path.join(tmp, f"l{i}.mcap"), False, args.messages))
            fast.append(one(os.path.join(tmp, f"f{i}.mcap"), True, args.messages))
    ml, mf = statistics.median(lib), statistics.median(fast)
    print(f"{args.messages} messages x {args.pairs} pairs, us a message (median): "
          f"mcap add_message {ml:.2f}, appender {mf:.2f}; ratio {ml / mf:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
