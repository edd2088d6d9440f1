"""``biped-walk sweep``: an (a, c, sigma_p) grid of MFPTs on dask.distributed, written line by
line and resumable (:mod:`biped_sim.app.sweep`)."""
from __future__ import annotations

import argparse
import re
import sys
from typing import Any

import numpy as np

from biped_sim.app.cliutil import CountProgress, json_text, number
from biped_sim.app.cli.common import EXAMPLES, usage_error
from biped_sim.app.sweep import KINDS
from biped_sim.model.params import MAX_SIGMA

NAME = "sweep"


def values(text: str) -> list[float]:
    """``1,2,3`` or ``lo:hi:n`` (n evenly spaced values, ends included)."""
    m = re.fullmatch(r"\s*([^:]+):([^:]+):(\d+)\s*", text)
    try:
        if m:
            lo, hi, n = float(m.group(1)), float(m.group(2)), int(m.group(3))
            if n < 1 or not np.isfinite([lo, hi]).all():
                raise ValueError
            # 12 significant digits: lo:hi:n gives 0.039999999999999994 where the same point
            # typed as 0.04 must resume it
            return [float(f"{v:.12g}") for v in np.linspace(lo, hi, n)]
        out = [float(t) for t in text.split(",") if t.strip()]
        if not out or not np.isfinite(out).all():
            raise ValueError
        return out
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not accepted: comma-separated numbers or lo:hi:n") from None


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register ``sweep`` (grid, sampling, cluster, ``--out``, ``--json``)."""
    parser = sub.add_parser(NAME, help="an (a, c, sigma) grid of MFPTs, basins or attractors on "
                            "Dask (LocalCluster or --scheduler), written line by line, resumable",
                            description="the MFPT (biped-walk mfpt: Monte Carlo and Markov chain), "
                                        "the basins (biped-walk basins) or the attractor of (13) "
                                        "of the paper's walker under the exact law over a grid "
                                        "of a, c (and push-off noise sigma_p), one Dask task per "
                                        "point; a sweep killed half way resumes from --out",
                            epilog=EXAMPLES[NAME],
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--kind", choices=KINDS, default="mfpt",
                        help="what each point computes: mfpt (Monte Carlo and Markov chain, "
                        "the default), basins (the stride map's interval and the full walker's "
                        "converged fraction of the rates plane) or bifurcation (the attractor "
                        "of (13), its period)")
    parser.add_argument("--a", type=values, default=[117.0],
                        help="gains a: comma-separated or lo:hi:n (default 117)")
    parser.add_argument("--c", type=values, default=[-5.5],
                        help="offsets c: comma-separated or lo:hi:n (default -5.5)")
    g = parser.add_argument_group("--kind mfpt only")
    g.add_argument("--sigma", type=values, default=None,
                   help=f"push-off noise sigma_p, p units, in (0, {MAX_SIGMA:g}] (default 0.03)")
    g.add_argument("--walks", type=number(int, 1, 10_000_000), default=None,
                   help="Monte Carlo walks per point (default 1000)")
    g.add_argument("--max-steps", type=number(int, 1, 100_000_000), default=None,
                   help="cap on the steps of one walk (default 100000)")
    g.add_argument("--seed", type=number(int, 0, 2 ** 63 - 1), default=None,
                   help="seed of the noise (default 0)")
    g.add_argument("--cells", type=number(int, 10, 20_000), default=None,
                   help="cells of the Markov chain (default 2000)")
    parser.add_argument("--workers", type=number(int, 1, 256), default=2,
                        help="workers of the LocalCluster (default 2; ignored with --scheduler)")
    parser.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                        help="an existing dask scheduler instead of a LocalCluster")
    parser.add_argument("--out", required=True, help="results, one JSON line per point "
                        "(appended; an existing file is resumed)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    return parser


def main(args: argparse.Namespace) -> int:
    """Run the sweep; the summary (points, already done, ran) at the end."""
    from biped_sim.app.sweep import grid, sweep
    if args.scheduler is not None and not re.fullmatch(r"tcp://[^\s:/]+:\d{1,5}", args.scheduler):
        return usage_error(f"--scheduler {args.scheduler!r} is not accepted: tcp://HOST:PORT")
    try:
        mfpt_only = {"--sigma": args.sigma, "--walks": args.walks, "--max-steps": args.max_steps,
                     "--seed": args.seed, "--cells": args.cells}
        given = [k for k, v in mfpt_only.items() if v is not None]
        if args.kind != "mfpt" and given:
            raise ValueError(f"{', '.join(given)} is not accepted with --kind {args.kind}: "
                             "the noise and sampling options are --kind mfpt's")
        sigma = args.sigma or [0.03]
        bad = [v for v in sigma if not 0.0 < v <= MAX_SIGMA]
        if bad:
            raise ValueError(f"--sigma {bad[0]:g} is not accepted: values in (0, {MAX_SIGMA:g}]")
        points = grid(args.a, args.c, sigma, walks=args.walks or 1000,
                      max_steps=args.max_steps or 100_000, seed=args.seed or 0,
                      cells=args.cells or 2000, kind=args.kind)
    except ValueError as exc:
        return usage_error(exc)
    bar = CountProgress("sweep:", len(points), "points")
    try:
        summary = sweep(points, args.out, workers=args.workers, scheduler=args.scheduler,
                        progress=lambda k, n: bar.update(k))
    except OSError as exc:
        return usage_error(f"--out {args.out}: {exc.strerror or exc}")
    finally:
        bar.done()
    if args.json:
        print(json_text(summary))
    else:
        print(f"sweep: {summary['points']} points, {summary['already_done']} already in "
              f"{summary['out']}, {summary['ran']} run on {summary['scheduler']}")
    sys.stdout.flush()
    return 0
