"""Benchmark of ``biped-walk analyze`` (biped_sim.app.analysis) on a 10,000-step bag.

Makes a linear+exact bag of 10,000 steps (and one of 1,000, for the memory comparison) through
the ROS nodes (:func:`biped_sim.app.run.run`, publish_rate defaults) in a temporary directory, then
in one run measures, best of ``--repeat``:

- the raw ``mcap`` reader: ``mcap.reader.make_reader(f).iter_messages()`` over the bag, no
  decoding, messages/s;
- :func:`biped_sim.bag.reader.iter_messages` over every message, messages/s;
- the analysis: all messages of the bag / wall time of :func:`biped_sim.app.analysis.analyze`;
- CDR decoding of the bag's joint_states: the hand parser (:mod:`biped_sim.bag.cdr`) against
  ``rclpy.serialization.deserialize_message`` and rosbags' ``deserialize_cdr`` (why the hand
  parser);
- memory: peak RSS growth (``VmHWM`` after minus before ``analyze``, each bag in a fresh
  interpreter) and the tracemalloc peak of ``analyze``, 10k-step bag vs 1k-step bag.

Usage: ``.venv/bin/python scripts/bench_analysis.py [--steps 10000] [--keep DIR]``
(domain id 58 for the runs).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

RSS_CHILD = r"""
import json, sys, time
def hwm():   # VmHWM: this process's peak RSS (ru_maxrss would include the forking parent's)
    with open("/proc/self/status") as f:
        return next(int(l.split()[1]) for l in f if l.startswith("VmHWM:"))
from biped_sim.app import analysis
from biped_sim.bag.reader import open_bag
import numpy, zstandard, biped_sim.theory.closed_form, biped_sim.theory.bifurcation   # imports before the baseline
b = open_bag(sys.argv[1])
before = hwm()
t0 = time.perf_counter()
a = analysis.analyze(b)
wall = time.perf_counter() - t0
after = hwm()
print(json.dumps(dict(before_kib=before, after_kib=after, growth_kib=after - before,
                      steps=a.steps, wall_s=wall)))
"""


def make_bag(path: str, steps: int, domain: int) -> float:
    from biped_sim.model.params import RunSettings, WalkerParams
    from biped_sim.app.run import run
    t0 = time.perf_counter()
    rep = run(WalkerParams(torque_law="exact"), RunSettings(steps=steps), bag=path,
              domain_id=domain, progress=False)
    if rep.state != "done" or rep.bag_note:
        raise SystemExit(f"run of {steps} steps: {rep.state} {rep.message} {rep.bag_note}")
    return time.perf_counter() - t0


def best(fn, repeat: int):
    t, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        t = min(t, time.perf_counter() - t0)
    return t, out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10_000)
    ap.add_argument("--small", type=int, default=1_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--keep", default=None, help="make/keep the bags in this directory")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    from mcap.reader import make_reader

    from biped_sim.app import analysis
    from biped_sim.bag import cdr
    from biped_sim.bag.reader import iter_messages, open_bag

    tmp = None
    d = args.keep
    if d is None:
        tmp = tempfile.TemporaryDirectory(prefix="bench_analysis_")
        d = tmp.name
    os.makedirs(d, exist_ok=True)
    big = os.path.join(d, f"linear_exact_{args.steps}.mcap")
    small = os.path.join(d, f"linear_exact_{args.small}.mcap")
    made = {}
    for path, n, dom in ((big, args.steps, 58), (small, args.small, 59)):
        if not os.path.exists(path):
            made[n] = make_bag(path, n, dom)
    bag = open_bag(big)
    n_msgs = bag.message_count

    def raw():
        with open(big, "rb") as f:
            return sum(1 for _ in make_reader(f).iter_messages(log_time_order=False))

    def ours():
        return sum(1 for _ in iter_messages(open_bag(big)))

    t_raw, c_raw = best(raw, args.repeat)
    t_it, c_it = best(ours, args.repeat)
    t_an, res = best(lambda: analysis.analyze(big), args.repeat)
    assert c_raw == c_it == n_msgs, (c_raw, c_it, n_msgs)
    assert res.steps == args.steps, res.steps

    # decoding: hand parser vs rclpy on the joint_states messages
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    js = [m[4] for m, _ in zip(iter_messages(bag, ["/joint_states"]), range(50_000))]
    t_hand, _ = best(lambda: [cdr.parse_joint_state(x) for x in js], args.repeat)
    t_rcl, _ = best(lambda: [deserialize_message(x, JointState) for x in js], args.repeat)
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    t_rb, _ = best(lambda: [store.deserialize_cdr(x, "sensor_msgs/msg/JointState") for x in js],
                   args.repeat)

    # memory
    import tracemalloc
    mem = {}
    for label, path in (("big", big), ("small", small)):
        out = subprocess.run([sys.executable, "-c", RSS_CHILD, path], cwd=ROOT,
                             capture_output=True, text=True, check=True)
        rss = json.loads(out.stdout.strip().splitlines()[-1])
        b = open_bag(path)
        tracemalloc.start()
        analysis.analyze(b)
        _cur, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        mem[label] = dict(rss_growth_kib=rss["growth_kib"], rss_peak_kib=rss["after_kib"],
                          tracemalloc_peak_bytes=peak,
                          steps=rss["steps"], bag_bytes=os.path.getsize(path),
                          messages=b.message_count)

    out = dict(
        bag=dict(steps=args.steps, messages=n_msgs, bytes=os.path.getsize(big),
                 make_s=made.get(args.steps)),
        raw_mcap_msgs_per_s=n_msgs / t_raw, iter_messages_msgs_per_s=n_msgs / t_it,
        analysis_msgs_per_s=n_msgs / t_an, analysis_wall_s=t_an,
        analysis_over_raw=(n_msgs / t_an) / (n_msgs / t_raw),
        iter_messages_over_raw=(n_msgs / t_it) / (n_msgs / t_raw),
        decode_joint_state_us=dict(hand=1e6 * t_hand / len(js), rclpy=1e6 * t_rcl / len(js),
                                   rclpy_over_hand=t_rcl / t_hand,
                                   rosbags=1e6 * t_rb / len(js), rosbags_over_hand=t_rb / t_hand),
        memory=mem,
        memory_ratio=dict(
            rss_peak_10k_over_1k=mem["big"]["rss_peak_kib"] / mem["small"]["rss_peak_kib"],
            rss_growth_10k_over_1k=(mem["big"]["rss_growth_kib"] / mem["small"]["rss_growth_kib"]
                                    if mem["small"]["rss_growth_kib"] else None),
            tracemalloc_peak_10k_over_1k=(mem["big"]["tracemalloc_peak_bytes"]
                                          / mem["small"]["tracemalloc_peak_bytes"]),
            bag_size_10k_over_1k=mem["big"]["bag_bytes"] / mem["small"]["bag_bytes"]),
    )
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"bag: {args.steps} steps, {n_msgs:,} messages, {out['bag']['bytes'] / 1e6:.1f} MB"
              + (f" (made in {made[args.steps]:.1f} s)" if args.steps in made else ""))
        print(f"raw mcap reader (no decoding): {out['raw_mcap_msgs_per_s']:>12,.0f} msg/s")
        print(f"bag.iter_messages:             {out['iter_messages_msgs_per_s']:>12,.0f} msg/s "
              f"({out['iter_messages_over_raw']:.2f}x raw)")
        print(f"analysis (all msgs / wall):    {out['analysis_msgs_per_s']:>12,.0f} msg/s "
              f"({out['analysis_over_raw']:.2f}x raw; target >= 0.5x) - {t_an:.2f} s for "
              f"{args.steps} steps")
        dj = out["decode_joint_state_us"]
        print(f"JointState decode: hand parser {dj['hand']:.2f} us, rclpy deserialize_message "
              f"{dj['rclpy']:.2f} us ({dj['rclpy_over_hand']:.1f}x slower), rosbags deserialize_cdr "
              f"{dj['rosbags']:.2f} us ({dj['rosbags_over_hand']:.1f}x slower)")
        for label in ("small", "big"):
            m = mem[label]
            print(f"memory, {m['steps']:>6} steps ({m['bag_bytes'] / 1e6:6.1f} MB bag): process "
                  f"peak RSS {m['rss_peak_kib']:>7,} KiB (growth during analyze "
                  f"{m['rss_growth_kib']:,} KiB), tracemalloc peak "
                  f"{m['tracemalloc_peak_bytes'] / 1024:>8,.0f} KiB")
        r = out["memory_ratio"]
        print(f"10k/1k ratios: bag size {r['bag_size_10k_over_1k']:.1f}x, process peak RSS "
              f"{r['rss_peak_10k_over_1k']:.3f}x, tracemalloc peak "
              f"{r['tracemalloc_peak_10k_over_1k']:.2f}x, RSS growth "
              + (f"{r['rss_growth_10k_over_1k']:.2f}x" if r["rss_growth_10k_over_1k"] is not None
                 else "n/a (0 KiB at 1k)"))
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
