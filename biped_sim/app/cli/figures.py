"""``biped-walk figures``: the paper's Figs 6-12 (and a cobweb, stick figures) from bags recorded
through the ROS nodes (:mod:`biped_sim.app.figures`)."""
from __future__ import annotations

import argparse
import math
from typing import Any

from biped_sim.app.cli.common import FIGURES_EXAMPLES, domain_id_type, steps_type, usage_error
from biped_sim.app.cliutil import domain_from_env, output_dir

NAME = "figures"


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register ``figures``: output folder, steps, kept bags, domain id, publish rate, subset."""
    parser = sub.add_parser(
        NAME, help="the paper's Figs 6-12 (and a cobweb, stick figures) from bags recorded "
        "through the ROS nodes",
        description="record each scenario through the ROS nodes (one process) to an MCAP bag, "
        "decode the bags and draw fig6..fig12, cobweb, stick (biped_sim/app/figures.py; "
        "docs/figures.md)", epilog=FIGURES_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    add = parser.add_argument
    add("--out", default="figures", help="output folder (default ./figures)")
    add("--steps", type=steps_type, default=300, help="steps per recorded walk (default "
        "300; the a = 120 walk falls at step 161: it needs >= 162 to show the fall)")
    add("--keep-bags", metavar="DIR", default=None,
        help="keep the recorded bags in DIR (default: a temporary folder, deleted)")
    add("--domain-id", type=domain_id_type, default=None,
        help="ROS_DOMAIN_ID for the runs (default: $ROS_DOMAIN_ID or 0)")
    add("--publish-rate", type=float, default=100.0,
        help="joint_states rate of the recorded walks, Hz sim time (default 100)")
    add("--only", default=None, metavar="NAMES", help="comma-separated subset of "
        "fig6,fig7,fig8,fig9,fig10,fig11,fig12,cobweb,stick,cot,basins,mfpt_sigma,mfpt_map "
        "(default all)")
    return parser


def main(args: argparse.Namespace) -> int:
    """Record, decode and draw; print the files written. A bad input: one line, exit 2."""
    import matplotlib
    matplotlib.use("Agg")
    from biped_sim.app.figures import FiguresError, make_figures     # matplotlib, scipy: lazy
    prog = "biped-walk figures"
    try:
        domain = domain_from_env() if args.domain_id is None else args.domain_id
        output_dir(args.out, "--out")
        if args.keep_bags is not None:
            output_dir(args.keep_bags, "--keep-bags")
    except ValueError as exc:
        return usage_error(exc, prog)
    only = [n.strip() for n in args.only.split(",") if n.strip()] if args.only else None
    if not (math.isfinite(args.publish_rate) and 0.0 < args.publish_rate <= 10_000.0):
        return usage_error(f"--publish-rate {args.publish_rate!r} is not accepted: the range "
                           "is (0, 10000] Hz", prog)
    try:
        files = make_figures(args.out, args.steps, keep_bags=args.keep_bags, domain_id=domain,
                             only=only, publish_rate=args.publish_rate)
    except FiguresError as exc:
        return usage_error(exc, prog)
    except OSError as exc:                           # a full disk while writing
        return usage_error(f"{exc.filename or args.out}: {exc.strerror}", prog)
    print("figures written:")
    for f in files:
        print(f"  {f}")
    return 0
