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
the simulator's wall clock when it published, the same clock as the reader's events, taken
right before it subscribes or unsubscribes). Only windows wholly inside the walk count. The
ratios are printed twice: over whole windows (an attached window then includes the matching
and the first repairs, a cost counted against the reader; a detached one begins while the
reader unmatches and frees its history, which slows it, in the reader's favour), and without
the first ``--guard`` s of every window (neither transient). Per mode:

- the median of the pair ratios, with a 95 % interval from a moving-block bootstrap (blocks of
  two neighbouring pairs within a walk: two neighbours share a detached window);
- the pooled ratio per walk (mean attached rate over mean detached rate);
- an A/A check of the method: each detached window against the detached ones beside it (6 s
  before and after), whose median should be about 100 %.

The exit code is 1 if a walk was not clean (crash, loss) or a median without the guard's
transients is below 90 %.

    .venv/bin/python scripts/bench_attach.py --modes processes,one --walks 3 --steps 20000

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


def median_interval(series: list[list[float]], level: float = 0.95,
                    block: int = 2) -> tuple[float, float]:
    """A moving-block bootstrap interval of the median of the pooled ``series`` (one list of
    ratios per walk, in order; blocks of ``block`` neighbours within a walk, seeded)."""
    rng = random.Random(0)
    blocks = [xs[i:i + block] for xs in series for i in range(max(len(xs) - block + 1, 1))]
    n = sum(len(xs) for xs in series)
    meds = []
    for _ in range(RESAMPLES):
        draw: list[float] = []
        while len(draw) < n:
            draw += rng.choice(blocks)
        meds.append(statistics.median(draw[:n]))
    meds.sort()
    tail = (1 - level) / 2
    return meds[int(tail * RESAMPLES)], meds[min(int((1 - tail) * RESAMPLES), RESAMPLES - 1)]


def windows(toggles: list, step_ns: list, guard_s: float = 0.0) -> list[tuple[str, float]]:
    """(``on`` / ``off``, steps/s) of each window between two toggles wholly inside the walk
    (between its first and its last step summary), in order, its first ``guard_s`` left out."""
    if not step_ns:
        return []
    out = []
    for (kind, a), (_next, b) in zip(toggles, toggles[1:]):
        a0 = a + int(guard_s * 1e9)
        if a < step_ns[0] or b > step_ns[-1] or b <= a0:
            continue
        n = sum(1 for t in step_ns if a0 <= t < b)
        out.append((kind, n / ((b - a0) / 1e9)))
    return out


def pair_ratios(wins: list[tuple[str, float]], kind: str = "on") -> list[float]:
    """Each ``kind`` window's rate over the mean of the detached windows beside it: for
    ``on``, the one before and the one after; for ``off`` (the A/A check), the detached ones
    two windows before and after."""
    out = []
    reach = (1,) if kind == "on" else (2,)
    for i, (k, rate) in enumerate(wins):
        if k != kind:
            continue
        off = [wins[j][1] for d in reach for j in (i - d, i + d)
               if 0 <= j < len(wins) and wins[j][0] == "off"]
        if off and statistics.mean(off) > 0:
            out.append(rate / statistics.mean(off))
    return out


def pooled(wins: list[tuple[str, float]]) -> Optional[float]:
    """Mean attached rate over mean detached rate (windows of equal length: a plain mean)."""
    on = [r for k, r in wins if k == "on"]
    off = [r for k, r in wins if k == "off"]
    return statistics.mean(on) / statistics.mean(off) if on and off and statistics.mean(off) else None


def verdict(name: str, series: list[list[float]]) -> tuple[Optional[float], str]:
    """The median of the pooled ``series`` and a line about it."""
    xs = [x for walk in series for x in walk]
    if not xs:
        return None, f"{name}: no window pairs (walks too short for --on/--off?)"
    med = statistics.median(xs)
    text = f"{name}: median of {len(xs)} {100 * med:.1f} %"
    if len(xs) > 1:
        lo, hi = median_interval(series)
        q = statistics.quantiles(xs, n=4)
        text += f" (95 % interval {100 * lo:.1f}-{100 * hi:.1f} %, quartiles {100 * q[0]:.1f}-{100 * q[2]:.1f} %)"
    return med, text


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
    p.add_argument("--guard", type=float, default=0.5,
                   help="s left out at the start of every window in the second verdict "
                        "(default 0.5)")
    p.add_argument("--run-timeout", type=float, default=600.0,
                   help="wall s a walk may take before it counts as a hang (default 600)")
    p.add_argument("--domains", default="164,165,166,167",
                   help="ROS domain ids to use in turn (default %(default)s)")
    p.add_argument("--json", metavar="OUT",
                   help="write every walk (its toggles, step times and windows) to this file")
    args = p.parse_args(argv)
    modes = args.modes
    args.modes = [m for m in modes.split(",") if m]
    if not args.modes or any(m not in bf.MODES for m in args.modes):
        p.error(f"--modes {modes!r}: give one, processes or both, comma-separated")
    args.domains = bf.parse_domains(p, args.domains)
    if args.walks < 1:
        p.error(f"--walks {args.walks}: give 1 or more")
    if args.steps < 100:
        p.error(f"--steps {args.steps}: give 100 or more (a window needs a few seconds of walk)")
    for name in ("on", "off"):
        if not 0 < getattr(args, name) < 600:
            p.error(f"--{name} {getattr(args, name)}: give seconds in (0, 600)")
    if not 0 <= args.guard < min(args.on, args.off):
        p.error(f"--guard {args.guard}: give seconds in [0, min(--on, --off))")
    if not 0 < args.run_timeout < 86400:
        p.error(f"--run-timeout {args.run_timeout}: give seconds in (0, 86400)")
    return args


def one_walk(args, mode: str, domain: int, work: Path, w: int) -> dict:
    """One walk with the toggling reader; its record (windows with and without the guard)."""
    res = bf.run_walk("toggle", mode, args.steps, domain, work, timeout=args.run_timeout)
    rec = dict(mode=mode, walk=w, ok=res.ok, missing=res.n_missing, rate=res.rate,
               error=res.error, toggles=res.toggles, step_ns=res.step_ns)
    for key, guard in (("whole", 0.0), ("guarded", args.guard)):
        wins = windows(res.toggles, res.step_ns, guard)
        rec[key] = dict(windows=wins, pairs=pair_ratios(wins), aa=pair_ratios(wins, "off"),
                        pooled=pooled(wins))
    whole = rec["whole"]
    print(f"{mode:9} walk {w}: {'clean' if res.ok else 'NOT CLEAN: ' + res.error}, "
          f"{res.steps_walked} steps, {res.n_missing} missing, {res.rate or 0:.1f} steps/s; "
          f"{len(whole['pairs'])} attached windows: "
          + ", ".join(f"{100 * x:.1f}" for x in whole["pairs"])
          + (f"; pooled {100 * whole['pooled']:.1f} %" if whole["pooled"] is not None else ""),
          flush=True)
    return rec


def main(argv=None) -> int:
    args = parse_args(argv)
    bf.READERS["toggle"] = ["--sleep", "0.02", "--toggle", f"{args.on:g},{args.off:g}"]
    print(f"bench_attach: {args.steps} steps a walk, the slow reader attached {args.on:g} s / "
          f"detached {args.off:g} s by turns, tree {bf.ROOT}", flush=True)
    record, failed = [], False
    with tempfile.TemporaryDirectory(prefix="bench_attach_") as tmp:
        for mode in args.modes:
            recs = [one_walk(args, mode, args.domains[len(record) % len(args.domains)],
                             Path(tmp), w + 1) for w in range(args.walks)]
            record += recs
            failed |= not all(r["ok"] for r in recs)
            for key, what in (("whole", "whole windows"),
                              ("guarded", f"the first {args.guard:g} s of each window left out")):
                series = [r[key]["pairs"] for r in recs if r["ok"]]
                med, text = verdict(f"attached / detached ({mode}, {what})", series)
                pools = [r[key]["pooled"] for r in recs if r["ok"] and r[key]["pooled"] is not None]
                _, aa = verdict("A/A detached / detached", [r[key]["aa"] for r in recs if r["ok"]])
                print(f"walk rate with the slow reader {text}; pooled per walk "
                      f"{', '.join(f'{100 * x:.1f}' for x in pools) or '-'} %; {aa} "
                      f"(target >= {100 * TARGET:.0f} %)", flush=True)
                if key == "guarded" and (med is None or med < TARGET):
                    failed = True
    if args.json:
        Path(args.json).write_text(json.dumps(record))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
