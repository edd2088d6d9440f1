"""``biped-walk mfpt``: the mean first-passage time (steps before a fall) of a noisy walk, by
Monte Carlo and by the Markov chain of the stochastic stride map (:mod:`biped_sim.app.mfpt`)."""
from __future__ import annotations

import argparse
from typing import Any

from biped_sim.app.cliutil import CountProgress, json_text, number
from biped_sim.app.cli.common import add_command, params_from_args, usage_error
from biped_sim.model.noise import Noise

NAME = "mfpt"


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register ``mfpt`` (walker flags, noise, walks, cap, seed, ``--json``)."""
    parser = add_command(sub, NAME, "mean first-passage time of a noisy walk: Monte Carlo and "
                         "the Markov chain of the stochastic stride map, from the period-1 "
                         "fixed point (or --x0's start state); --law defaults to exact here",
                         json_help="print JSON",
                         noise=True)
    g = parser.add_argument_group("noise and sampling (biped_sim/model/noise.py; the noise_* "
                                  "flags above)")
    g.add_argument("--walks", type=number(int, 1, 10_000_000), default=4000,
                   help="Monte Carlo walks (default 4000)")
    g.add_argument("--max-steps", type=number(int, 1, 100_000_000), default=100_000,
                   help="cap on the steps of one walk; a walk still going there is censored "
                        "(default 100000)")
    g.add_argument("--cells", type=number(int, 10, 20_000), default=2000,
                   help="cells of the Markov chain's grid (default 2000)")
    return parser


def main(args: argparse.Namespace) -> int:
    """Print both estimates and how they were made."""
    if args.torque_law is None:
        args.torque_law = "exact"            # the law that walks the gait (the paper's falls)
    try:
        params = params_from_args(args)
        noise = Noise.of(params)
        if not noise.any:
            raise ValueError("no noise source is on: a noiseless walk is deterministic "
                             "(biped-walk simulate walks it); give a --noise-* flag")
    except ValueError as exc:
        return usage_error(exc)
    from biped_sim.app.mfpt import mfpt, ratio_text
    bar = CountProgress("mfpt:", args.walks, "walks")
    try:
        out = mfpt(params, noise, args.walks, args.max_steps, cells=args.cells, progress=bar.update,
                   from_x0=args.x0 is not None)
    finally:
        bar.done()
    if args.json:
        print(json_text(out))
        return 0
    ci = out["mfpt_ci"]
    print(f"plant={params.plant} law={params.torque_law} noise: impulse {noise.impulse:g}, torque "
          f"{noise.torque:g}, sensor {', '.join(f'{v:g}' for v in noise.sensor)}, terrain "
          f"{noise.terrain:g}, push {noise.push:g}; seed {noise.seed}")
    print(f"start (theta0, theta_dot0, gamma0, gamma_dot0): {out['start_note']}: "
          f"{', '.join(f'{v:.10g}' for v in out['start'])}")
    print(f"Monte Carlo ({out['monte_carlo_path']}; {out['walks']} walks, {out['falls']} fell, "
          f"{out['censored']} censored at {out['max_steps']} steps, {out['monte_carlo_s']} s):")
    print(f"  MFPT {ratio_text(out['mfpt_monte_carlo'])} steps, 95 % interval "
          f"[{ratio_text(ci[0])}, {ratio_text(ci[1])}] ({out['method']})")
    if out["mfpt_markov"] is None:
        print(f"Markov chain: not computed: {out['markov_note']}")
    else:
        g = out["grid"]
        print(f"Markov chain ({g['cells']} cells on [{g['lo']:.6g}, {g['hi']:.6g}), "
              f"{out['markov_s']} s): MFPT {out['mfpt_markov']:.6g} steps; second eigenvalue "
              f"{out['lambda2']:.8f}, 1/(1 - lambda2) = {ratio_text(out['mfpt_lambda2'])}")
        print(f"agree (Markov inside the Monte Carlo interval): {'yes' if out['agree'] else 'NO'}")
    return 0
