"""``biped-walk simulate``: walk N steps of a plant under a torque law (the reference walker)."""
from __future__ import annotations

import argparse
from typing import Any

from biped_sim.app.cliutil import json_text
from biped_sim.app.cli.common import (add_command, params_from_args, step_size_type, steps_type,
                                      usage_error)

NAME = "simulate"


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register ``simulate`` (parameter flags, ``--steps``, ``--step-size``, ``--json``)."""
    parser = add_command(sub, NAME, "walk N steps of a plant under a torque law (reference walker)",
                         noise=True)
    parser.add_argument("--steps", type=steps_type, default=100, help="steps to walk (default 100)")
    parser.add_argument("--step-size", type=step_size_type, default=None,
                        help="integrator step, normalised time (default 0.05)")
    parser.add_argument("--json", action="store_true", help="print JSON")
    return parser


def main(args: argparse.Namespace) -> int:
    """Walk ``args.steps`` steps (:func:`biped_sim.model.hybrid.walk`); print the stride
    quantities ``x_k, tau_k, u_k, p_k`` (the first and last ten) and the end or the fall."""
    try:
        params = params_from_args(args)
    except ValueError as exc:
        return usage_error(exc)
    from biped_controller.laws import impulse, torque_law     # numba: lazy (common.py docstring)
    from biped_sim.model import integrator
    from biped_sim.model.hybrid import walk
    from biped_sim.model.noise import Noise
    import numpy as np
    steps = args.steps
    r = walk(params, torque_law(params.torque_law), impulse, steps,
             step=args.step_size or integrator.DEFAULT_STEP)
    from biped_sim.model.energetics import walk_energetics
    en = walk_energetics(params, r.start, r.strike, r.u, r.p, r.tau,
                         slopes=r.extra.get("ground_slope"), push_work=r.extra.get("push_work"))
    if args.json:
        noise = {k: np.asarray(v).tolist() for k, v in r.extra.items()}
        print(json_text(dict(r.to_json(), parameters=params.as_dict(), energetics=en,
                             noise=dict(Noise.of(params).as_dict(), **noise))))
        return 0
    print(f"plant={params.plant} law={params.torque_law} x0={params.x0:g}: "
          f"walked {r.steps_walked} of {steps} steps")
    if params.noisy:
        print("noise: " + ", ".join(f"{k} {v:g}" for k, v in params.noise_on().items())
              + " (u_k, p_k: what the plant applied)")
    show = range(r.steps_walked) if r.steps_walked <= 20 else list(range(10)) + list(
        range(r.steps_walked - 10, r.steps_walked))
    print(f"{'k':>7}{'x_k':>16}{'tau_k':>12}{'u_k':>14}{'p_k':>14}{'theta0_k - beta/2':>20}")
    for k in show:
        print(f"{k:>7}{r.x[k]:>16.10f}{r.tau[k]:>12.6f}{r.u[k]:>14.8f}{r.p[k]:>14.8f}"
              f"{r.start[k, 0] - 0.5 * params.strike_angle:>20.3e}")
    if r.fell:
        print(f"FELL: {r.fall_reason}")
    else:
        print(f"final x_{r.steps_walked} = {r.x[-1]:.12f}")
    print(energetics_line(en))
    return 0


def energetics_line(en: dict) -> str:
    """One line of a walk's energetics totals (:func:`biped_sim.model.energetics.walk_energetics`)."""
    t, si = en["totals"], en["si"]
    if not t["steps"]:
        return "energetics: no step completed"
    speed = "-" if si["speed_m_per_s"] is None else f"{si['speed_m_per_s']:.6g} m/s"
    cot = "-" if t["cost_of_transport"] is None else f"{t['cost_of_transport']:.6g}"
    return (f"energetics (Kuo 2002's split), per step: push-off {si['pushoff_work_J'] / t['steps']:.6g} J, "
            f"collision {si['collision_loss_J'] / t['steps']:.6g} J, gravity "
            f"{si['gravity_work_J'] / t['steps']:.6g} J, hip {si['hip_work_J'] / t['steps']:.6g} J; "
            f"speed {speed}, cost of transport {cot}")
