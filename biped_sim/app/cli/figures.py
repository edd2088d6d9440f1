"""``biped-walk figures``: the paper's Figs 6-12 (and a cobweb, stick figures) from bags recorded
through the ROS nodes."""
from __future__ import annotations

import math
import sys

from biped_sim.app.figures import FiguresError, make_figures


def cmd_figures(args) -> int:
    import matplotlib
    matplotlib.use("Agg")
    from biped_sim.app.cliutil import domain_from_env
    try:
        domain = domain_from_env() if args.domain_id is None else args.domain_id
    except ValueError as exc:
        sys.stderr.write(f"biped-walk figures: error: {exc}\n")
        return 2
    only = [n.strip() for n in args.only.split(",") if n.strip()] if args.only else None
    if not (math.isfinite(args.publish_rate) and 0.0 < args.publish_rate <= 10_000.0):
        sys.stderr.write(f"biped-walk figures: error: --publish-rate {args.publish_rate!r} is not "
                         "accepted: the range is (0, 10000] Hz\n")
        return 2
    try:
        files = make_figures(args.out, args.steps, keep_bags=args.keep_bags, domain_id=domain,
                             only=only, publish_rate=args.publish_rate)
    except FiguresError as exc:
        sys.stderr.write(f"biped-walk figures: error: {exc}\n")
        return 2
    print("figures written:")
    for f in files:
        print(f"  {f}")
    return 0
