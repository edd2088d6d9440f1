"""Figures for the README (headless, Agg): python scripts/make_figures.py [--out docs]

1. docs/feasibility.png -- the stride map (13)'s attractor over a (the paper's Fig. 8 range
   around a1) with the midstance limit x = -beta/2 below which a step cannot be walked: the
   period-2 branch crosses it at a = 119.80, before the paper's a = 120.
2. docs/paper_law_divergence.png -- |theta0_k - beta/2| along walks of the linear plant under
   the paper's law (12) (grows like 17.17^k from round-off) and under the measured/exact laws.
"""
from __future__ import annotations

import argparse
import math
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from biped_controller.laws import impulse, torque_law  # noqa: E402
from biped_sim.model.hybrid import walk
from biped_sim.model.params import WalkerParams
from biped_sim.theory.closed_form import feasible_a_range, fixed_points, period2_points, theory  # noqa: E402


def _attractor(p: WalkerParams, a: float, n_skip: int = 1000, n_keep: int = 200) -> np.ndarray:
    """Points of (13)'s attractor at gain a, iterated from x01 (empty if the orbit escapes)."""
    S, cb, c = p.impulse_scale, math.cos(p.strike_angle), p.impulse_offset_c
    x = fixed_points(p)[0]
    xs = []
    for k in range(n_skip + n_keep):
        x = cb * x + S * (a * x * x + c)
        if not math.isfinite(x) or abs(x) > 10:
            return np.array([])
        if k >= n_skip:
            xs.append(x)
    return np.array(xs)


def feasibility(out: str) -> None:
    p = WalkerParams()
    beta = p.strike_angle
    a_p1, a_p2 = feasible_a_range(p)
    th = theory(p)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.4), gridspec_kw=dict(width_ratios=[1.3, 1]))
    for ax, (lo, hi) in zip(axes, ((100.0, 124.0), (119.5, 120.3))):
        for a in np.linspace(lo, hi, 900):
            xs = _attractor(p, a)
            ok = xs < -beta / 2
            ax.plot(np.full(ok.sum(), a), xs[ok], ",", color="k")
            ax.plot(np.full((~ok).sum(), a), xs[~ok], ".", color="tab:red", ms=1)
        ax.axhline(-beta / 2, color="tab:red", lw=1, ls="--",
                   label=r"midstance limit $x=-\beta/2$ ((16))")
        ax.axvline(th.a1, color="tab:blue", lw=1, ls=":", label=f"$a_1$ = {th.a1:.4f} (19)")
        ax.axvline(a_p2, color="tab:orange", lw=1, ls=":",
                   label=f"period-2 walkable only below a = {a_p2:.4f}")
        ax.axvline(120.0, color="tab:purple", lw=1, ls=":", label="paper's period-2 case a = 120")
        x03, x04 = period2_points(p, 120.0)
        ax.plot([120, 120], [x03, x04], "o", color="tab:purple", ms=4,
                label=f"(22) at a=120: {x03:.4f}, {x04:.4f}")
        ax.set_xlim(lo, hi)
        ax.set_xlabel("impulse gain a  (c = -5.5, beta = 0.4 rad)")
    axes[0].set_ylim(-0.235, -0.17)
    axes[1].set_ylim(-0.222, -0.19)
    axes[0].set_ylabel(r"attractor of (13): $x_k$")
    axes[0].set_title("Stride map (13): red = a step that cannot pass midstance", fontsize=10)
    axes[1].set_title(f"zoom; period-1 walkable to a = {a_p1:.2f}, stable only below $a_1$",
                      fontsize=9)
    axes[1].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(out, dpi=130)
    plt.close(fig)


def divergence(out: str) -> None:
    p = WalkerParams()
    x01 = fixed_points(p)[0]
    fig, ax = plt.subplots(figsize=(8, 3.8))
    for law, style in (("paper", "o-"), ("measured", "s-"), ("exact", "^-")):
        q = p.replace(torque_law=law)
        r = walk(q, torque_law(law), impulse, 40, x0=x01)
        dev = np.abs(r.start[:, 0] - p.strike_angle / 2) + 1e-18
        ax.semilogy(np.arange(dev.size), dev, style, ms=3,
                    label=f"{law}: {r.steps_walked} steps" + (" then falls" if r.fell else ""))
    k = np.arange(0, 14)
    ax.semilogy(k, 1e-16 * 17.1697 ** k, "k--", lw=0.8, label=r"$10^{-16}\cdot 17.17^k$")
    ax.set_xlabel("step k (linear plant, started exactly on the fixed point)")
    ax.set_ylabel(r"$|\theta_{0,k} - \beta/2|$")
    ax.set_title("(12) ignores theta0: round-off grows by the multiplier -17.17 per step")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=130)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="docs", help="output folder (default docs)")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    feasibility(os.path.join(args.out, "feasibility.png"))
    divergence(os.path.join(args.out, "paper_law_divergence.png"))
    print(f"wrote {args.out}/feasibility.png and {args.out}/paper_law_divergence.png")


if __name__ == "__main__":
    main()
