#!/usr/bin/env python3
"""The walk's rate with a slow foreign reader attached, against without, within one walk.

Issue 9's target: the walk rate with a slow foreign subscriber attached is at least 90 % of the
rate without. ``bench_foreign.py --variants slow`` compares whole walks with and without the
reader, run one after the other; on this shared 2-core host the speed drifts by 20-30 % over
minutes, so single ratios there range 60-126 % and a median of 8 pairs moves by 5-10 % from one
bench to the next. Here the reader (``foreign_reader.py --sleep 0.02 --toggle ON,OFF``: 20 ms
in every callback, reliable keep_all, every public topic) is started before the walk and then
attaches (makes its subscriptions) for ON s and detaches (destroys them) for OFF s, by turns,
while one long walk runs. Each attached window is compared with the detached windows just
before and after it, so the machine's drift cancels out at the scale of seconds, not minutes.

The rate of a window is the step summaries the bag logged in it over its length (log times:
the simulator's wall clock when it published, the same clock as the reader's events). Only
windows wholly inside the walk count. An attached window includes the subscriptions' creation
and matching and the first messages' repairs (a cost of attaching, counted against the
reader). Printed per walk: each window pair's ratio; over all walks of a mode: the median of
the pair ratios with a 95 % bootstrap interval, and the pooled ratio (steps / s attached over
steps / s detached). As a check of the method, the same windows give each detached window
against the detached ones 6 s before and after it (A/A): medians 95-112 % per walk on this
host, single windows 61-136 %: a walk's median of about ten pairs is good to about 5-10 %, so
a verdict takes several walks.
The exit code is 1 if a walk was not clean (crash, loss) or a median is below 90 %.

    .venv/bin/python scripts/bench_attach.py --modes processes,one --walks 2 --steps 20000

``--domains`` (default 164-167) must be ids no test or other bench is using at the time.
"""
from __future__ import annotations

import argparse
import json
import random
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Optional

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_foreign as bf  # noqa: E402

TARGET = 0.9
#: resamples of the bootstrap interval of a median (seeded: the same data, the same interval)
RESAMPLES = 4000


def median_interval(xs: list[float], level: float = 0.95) -> tuple[float, float]:
    """A percentile-bootstrap interval of the median of ``xs`` (seeded)."""
    rng = random.Random(0)
    meds = sorted(statistics.median(rng.choices(xs, k=len(xs))) for _ in range(RESAMPLES))
    tail = (1 - level) / 2
    return meds[int(tail * RESAMPLES)], meds[min(int((1 - tail) * RESAMPLES), RESAMPLES - 1)]


def windows(toggles: list, step_ns: list) -> list[tuple[str, float]]:
    """(``on`` / ``off``, steps/s) of each window between two toggles wholly inside the walk
    (between its first and its last step summary), in order."""
    if not step_ns:
        return []
    out = []
    for (kind, a), (_next, b) in zip(toggles, toggles[1:]):
        if a < step_ns[0] or b > step_ns[-1] or b <= a:
            continue
        n = sum(1 for t in step_ns if a <= t < b)
        out.append((kind, n / ((b - a) / 1e9)))
    return out


def pair_ratios(wins: list[tuple[str, float]]) -> list[float]:
    """Each attached window's rate over the mean of the detached windows beside it (the one
    before and the one after, those that exist)."""
    out = []
    for i, (kind, rate) in enumerate(wins):
        if kind != "on":
            continue
        off = [r for j in (i - 1, i + 1) if 0 <= j < len(wins) and wins[j][0] == "off"
               for r in [wins[j][1]]]
        if off and statistics.mean(off) > 0:
            out.append(rate / statistics.mean(off))
    return out


def pooled(wins: list[tuple[str, float]]) -> Optional[float]:
    """Mean attached rate over mean detached rate (windows of equal length: a plain mean)."""
    on = [r for k, r in wins if k == "on"]
    off = [r for k, r in wins if k == "off"]
    return statistics.mean(on) / statistics.mean(off) if on and off and statistics.mean(off) else None


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="example: bench_attach.py --modes processes --walks 1 "
                                       "--steps 10000 --on 2 --off 2")
    p.add_argument("--modes", default="one,processes", help="one, processes (default both)")
    p.add_argument("--walks", type=int, default=2, help="walks per mode (default 2)")
    p.add_argument("--steps", type=int, default=20000, help="steps per walk (default 20000)")
    p.add_argument("--on", type=float, default=3.0, help="s attached per turn (default 3)")
    p.add_argument("--off", type=float, default=3.0, help="s detached per turn (default 3)")
    p.add_argument("--run-timeout", type=float, default=600.0,
                   help="wall s a walk may take before it counts as a hang (default 600)")
    p.add_argument("--domains", default="164,165,166,167",
                   help="ROS domain ids to use in turn (default %(default)s)")
    p.add_argument("--json", metavar="OUT", help="write the windows of every walk to this file")
    args = p.parse_args(argv)
    args.modes = [m for m in args.modes.split(",") if m]
    if not args.modes or any(m not in bf.MODES for m in args.modes):
        p.error(f"--modes takes one, processes: {args.modes}")
    args.domains = bf.parse_domains(p, args.domains)
    if args.walks < 1 or args.steps < 100:
        p.error("--walks >= 1 and --steps >= 100")
    if not (0 < args.on < 600 and 0 < args.off < 600):
        p.error(f"--on and --off take seconds in (0, 600): {args.on}, {args.off}")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    bf.READERS["toggle"] = ["--sleep", "0.02", "--toggle", f"{args.on:g},{args.off:g}"]
    print(f"bench_attach: {args.steps} steps a walk, the slow reader attached {args.on:g} s / "
          f"detached {args.off:g} s by turns, tree {bf.ROOT}", flush=True)
    record, bad, medians = [], 0, {}
    with tempfile.TemporaryDirectory(prefix="bench_attach_") as tmp:
        n = 0
        for mode in args.modes:
            ratios, pools = [], []
            for w in range(args.walks):
                domain = args.domains[n % len(args.domains)]
                n += 1
                res = bf.run_walk("toggle", mode, args.steps, domain, Path(tmp),
                                  timeout=args.run_timeout)
                wins = windows(res.toggles, res.step_ns)
                each, pool = pair_ratios(wins), pooled(wins)
                bad += not res.ok
                ratios += each
                pools += [pool] if pool else []
                record.append(dict(mode=mode, walk=w + 1, ok=res.ok, missing=res.n_missing,
                                   rate=res.rate, windows=wins, pair_ratios=each, pooled=pool))
                print(f"{mode:9} walk {w + 1}: {'clean' if res.ok else 'NOT CLEAN: ' + res.error}, "
                      f"{res.steps_walked} steps, {res.n_missing} missing, "
                      f"{res.rate or 0:.1f} steps/s; {len(each)} attached windows: "
                      + ", ".join(f"{100 * x:.1f}" for x in each)
                      + (f"; pooled {100 * pool:.1f} %" if pool else ""), flush=True)
            med = statistics.median(ratios) if ratios else None
            medians[mode] = med
            print(f"walk rate with the slow reader attached / detached ({mode}): median of "
                  f"{len(ratios)} window pairs "
                  + (f"{100 * med:.1f} %" if med else "n/a")
                  + (f" (95 % bootstrap interval {100 * median_interval(ratios)[0]:.1f}-"
                     f"{100 * median_interval(ratios)[1]:.1f} %, quartiles "
                     f"{100 * statistics.quantiles(ratios, n=4)[0]:.1f}-"
                     f"{100 * statistics.quantiles(ratios, n=4)[2]:.1f} %)" if len(ratios) > 1 else "")
                  + (f", pooled per walk {', '.join(f'{100 * p:.1f}' for p in pools)} %"
                     if pools else "") + f" (target >= {100 * TARGET:.0f} %)", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(record, indent=1))
    return 1 if bad or any(m is None or m < TARGET for m in medians.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
