#!/usr/bin/env python3
"""Walk rate across three hosts against one host, and the UDP receive-buffer overflows.

- across hosts: ``biped-record`` (host a), ``biped-controller`` (host b), ``biped-sim``
  (host c) in three network namespaces joined by a bridge (tests/hosts/netns.py), discovery
  ``subnet`` (multicast) or ``static`` (``--static-peers``);
- one host: ``biped-walk run --processes`` (simulator and controller as processes, recording
  in the parent) inside one namespace of its own, DDS on loopback, so its counters are its own
  (Fast DDS uses shared memory there: few UDP datagrams; across namespaces every message is one).

The rate is steps/s from the first to the last ``step_summary`` receive time in each bag
(start-up and discovery excluded); the whole command's wall time is printed beside it. The
UDP counters are /proc/net/snmp inside each namespace, before and after. Printed, never
asserted: one run per mode unless ``--repeat``. Needs root (network namespaces). Domain id 69.

    .venv/bin/python scripts/bench_hosts.py [--steps 1000] [--discovery subnet|static] [--repeat 1]
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "hosts"))

import netns  # noqa: E402
from stack import CONFIG, Stack, Walk, assert_complete_bag, base_env, step_log_times  # noqa: E402

DOMAIN = 69


#: a gap between two step summaries longer than this many median gaps counts as a stall
STALL_FACTOR = 10.0


def step_times(bag: Path) -> list[int]:
    """The sorted receive times (ns) of the bag's step summaries: one read of the bag for
    :func:`rate` and :func:`stalls`."""
    return sorted(step_log_times(bag))


def rate(times: list[int]) -> tuple[int, float]:
    """(steps, steps/s between the first and the last step summary's receive time)."""
    if len(times) < 2:
        return len(times), float("nan")
    return len(times), (len(times) - 1) / ((times[-1] - times[0]) / 1e9)


def stalls(times: list[int]) -> tuple[int, float, float]:
    """(stalls, their total s, the longest gap s) between consecutive step summaries: a stall is
    a gap over STALL_FACTOR median gaps (a repair waiting for a heartbeat, say); these tell a
    run slowed throughout from one that stopped now and then."""
    gaps = sorted((b - a) / 1e9 for a, b in zip(times, times[1:]))
    if not gaps:
        return 0, 0.0, 0.0
    limit = STALL_FACTOR * gaps[len(gaps) // 2]
    long = [g for g in gaps if g > limit]
    return len(long), sum(long), gaps[-1]


def across_hosts(steps: int, mode: str, out: Path) -> dict:
    net = netns.Network.create()
    try:
        t0 = time.monotonic()
        s = Stack(net, DOMAIN, out, Walk(steps=steps, mode=mode)).start()
        codes = s.wait_all(600.0)
        wall = time.monotonic() - t0
        if codes != {"recorder": 0, "controller": 0, "simulator": 0}:
            raise SystemExit(f"across hosts: exit codes {codes}\n{s.report()}")
        messages = sum(t.count for t in assert_complete_bag(s.bag, steps).topics.values())
        times = step_times(s.bag)
        n, r = rate(times)
        udp = {k: s.udp_delta(k) for k in net.hosts}
        return dict(steps=n, rate=r, wall=wall, stalls=stalls(times), rcvbuf={k: u["RcvbufErrors"] for k, u in udp.items()},
                    datagrams=udp["a"]["InDatagrams"], messages=messages)
    finally:
        net.destroy()


def one_host(steps: int, out: Path) -> dict:
    net = netns.Network.create(keys=("a",))
    try:
        host = net["a"]
        before = netns.udp_counters(host)
        bag = out / "one_host.mcap"
        argv = [*host.exec_prefix(), "env", "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST",
                str(Path(sys.executable).parent / "biped-walk"), "run", "--processes",
                "--params-file", CONFIG, "--steps", str(steps), "--bag", str(bag), "--overwrite",
                "--domain-id", str(DOMAIN), "--no-progress", "--json"]
        t0 = time.monotonic()
        r = subprocess.run(argv, capture_output=True, text=True, env=base_env(), timeout=600)
        wall = time.monotonic() - t0
        if r.returncode != 0:
            raise SystemExit(f"one host: exit {r.returncode}: {r.stderr[-2000:]}")
        messages = sum(t.count for t in assert_complete_bag(bag, steps).topics.values())
        times = step_times(bag)
        n, rt = rate(times)
        after = netns.udp_counters(host)
        return dict(steps=n, rate=rt, wall=wall, stalls=stalls(times),
                    rcvbuf={"a": after["RcvbufErrors"] - before["RcvbufErrors"]},
                    datagrams=after["InDatagrams"] - before["InDatagrams"], messages=messages)
    finally:
        net.destroy()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--discovery", choices=("subnet", "static"), default="subnet")
    ap.add_argument("--repeat", type=int, default=1)
    opts = ap.parse_args()
    why = netns.why_unusable()
    if why:
        sys.stderr.write(f"bench_hosts: {why}\n")
        return 2
    netns.register_atexit()
    netns.sweep_stale()
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_hosts_") as tmp:
        for i in range(opts.repeat):
            out = Path(tmp) / f"run{i}"             # a bag of its own per repeat
            out.mkdir()
            rows.append((f"three hosts ({opts.discovery})", across_hosts(opts.steps, opts.discovery, out)))
            rows.append(("one host (run --processes)", one_host(opts.steps, out)))
    print(f"{opts.steps} steps, paper_period1.yaml, unpaced, {os.cpu_count()} cores")
    print("| run | steps/s (first to last step) | whole command s | messages in the bag | UDP "
          "datagrams received on the recorder's host | RcvbufErrors per host | stalls: count, "
          f"total s, longest gap s (gaps over {STALL_FACTOR:g} median steps) |")
    print("|---|---|---|---|---|---|---|")
    for name, m in rows:
        errs = ", ".join(f"{k}: {v}" for k, v in m["rcvbuf"].items())
        n_st, total, longest = m["stalls"]
        print(f"| {name} | {m['rate']:.1f} | {m['wall']:.1f} | {m['messages']} | {m['datagrams']} "
              f"| {errs} | {n_st}, {total:.2f}, {longest:.3f} |")
    cross = [m["rate"] for name, m in rows if name.startswith("three")]
    single = [m["rate"] for name, m in rows if name.startswith("one")]
    print(f"rate across hosts / one host: {sum(cross) / len(cross) / (sum(single) / len(single)):.3f}")
    if len(cross) > 1:
        pairs = [c / o for c, o in zip(cross, single)]
        print(f"per run (each across-hosts run over the one-host run after it): "
              f"{', '.join(f'{r:.3f}' for r in pairs)}; median {statistics.median(pairs):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
