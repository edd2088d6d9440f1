"""The paper's Figs 6-12 (and a return-map cobweb and a stick-figure strip) from recorded bags.

Every figure of a simulated gait is drawn from an MCAP bag recorded through the ROS nodes
(``biped_sim.app.run.run``: simulator, controller and recorder in one process): the samples on
``joint_states``, the pre-impact states on ``heel_strike`` and the commands on
``hip_torque_cmd`` / ``heel_impulse_cmd``, converted back to the paper's normalised units with
:mod:`biped_sim.model.units`. Fig 8 (a bifurcation diagram of the stride map (13)) comes from
:mod:`biped_sim.theory.bifurcation`, with the step starts of the recorded walks laid over it.

No pyplot and no backend choice here (``matplotlib.figure.Figure`` only); the CLI selects Agg.
No rclpy in reading: :func:`read_walk` decodes with :func:`biped_sim.bag.walk.rebuild_walk`;
:func:`record` imports :mod:`biped_sim.app.run` (the ROS nodes) when it is called.

Figures (file names under ``out``):

============== =============================================================================
fig6.png        period-1 phase plane, linear plant, a = 117 (the paper's Fig 6)
fig7.png        period-1 time series: theta, gamma, their rates, u_k and p_k (Fig 7)
fig8.png        bifurcation diagram over a in (0, 300) at c = -5.5, infeasible spans (Fig 8)
fig9.png        a = 120 (the paper's period-2 case, falls) beside a period-2 gait that passes
                midstance, a = 119.75 (Fig 9)
fig10.png       their time series (Fig 10)
fig11.png       cubic plant (25) limit cycle at a = 117, linear gait overlaid (Fig 11)
fig12.png       its time series (Fig 12)
fig_cobweb.png  return map x_k -> x_{k+1} with cobwebs of the recorded walks
fig_stick.png   stick-figure strip of the period-1 gait (legs from :mod:`biped_sim.model.kinematics`)
fig_cost_of_transport.png  mechanical cost of transport of the paper's period-1 gait over (a, c)
                (no bag: closed forms), with Garcia's and Kuo's walkers at equal speed (issue 12)
fig_basins.png  basins of attraction of the gait: the stride map's interval on a cobweb, the
                exact and the paper's law over (theta_dot0, gamma_dot0) and theta0 offsets (no
                bag: the reference walker; issue 13)
fig_mfpt_sigma.png  mean first-passage time against sigma_p (log-log) for a = 100, 110, 117,
                119: Markov chain of (13) and, at a = 117, Monte Carlo with 95 % intervals
                (no bag: :mod:`biped_sim.app.mfpt_figures`; issue 13)
fig_mfpt_map.png  MFPT over (a, c) at sigma_p = 0.03 from the chain; no stable fixed point
                marked (no bag; issue 13)
============== =============================================================================
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence

import numpy as np

from biped_sim.bag import contract
from biped_sim.bag.reader import open_bag
from biped_sim.bag.walk import KIND_START, KIND_STRIKE, rebuild_walk, values_at
from biped_sim.model import kinematics
from biped_sim.model.params import RunSettings, WalkerParams, specs
from biped_sim.theory.closed_form import fixed_points, period2_points, feasible_a_range, a1 as a1_of, stride_map
from biped_sim.model.units import S_PER_NS

__all__ = ["FiguresError", "Scenario", "Walk", "SCENARIOS", "FIGURES", "read_walk", "record",
           "make_figures", "scenario_params"]

# figure name -> (file, the scenarios it needs, one-line description)
FIGURES = {
    "fig6": ("fig6.png", ("period1_a117",), "period-1 phase plane, linear plant, a = 117"),
    "fig7": ("fig7.png", ("period1_a117",), "period-1 time series, linear plant, a = 117"),
    "fig8": ("fig8.png", ("period1_a117", "a120", "period2_a119_75"),
             "bifurcation diagram over a in (0, 300), c = -5.5"),
    "fig9": ("fig9.png", ("a120", "period2_a119_75"),
             "a = 120 (falls) beside the period-2 gait at a = 119.75: phase planes"),
    "fig10": ("fig10.png", ("a120", "period2_a119_75"),
              "a = 120 (falls) beside the period-2 gait at a = 119.75: time series"),
    "fig11": ("fig11.png", ("cubic_a117", "period1_a117"),
              "cubic plant (25) limit cycle at a = 117: phase plane"),
    "fig12": ("fig12.png", ("cubic_a117", "period1_a117"),
              "cubic plant (25) limit cycle at a = 117: time series"),
    "cobweb": ("fig_cobweb.png", ("period1_a117", "a120", "period2_a119_75"),
               "return map x_k -> x_{k+1}: stride map (13) and the recorded walks"),
    "stick": ("fig_stick.png", ("period1_a117",), "stick-figure strip of the period-1 gait"),
    "cot": ("fig_cost_of_transport.png", (), "cost of transport of the paper's gait over (a, c), "
            "Garcia's slope walker and Kuo's push-off walker at equal speed"),
    "basins": ("fig_basins.png", (), "basins of attraction: the stride map's interval, the "
               "exact and the paper's law over (theta_dot0, gamma_dot0) and theta0 offsets"),
    "mfpt_sigma": ("fig_mfpt_sigma.png", (), "mean first-passage time against sigma_p for a few "
                   "a (a = 117: Markov chain and Monte Carlo)"),
    "mfpt_map": ("fig_mfpt_map.png", (), "mean first-passage time over (a, c) at sigma_p = 0.03 "
                 "(Markov chain)"),
}


class FiguresError(Exception):
    """A figure that cannot be made (a run that recorded nothing, a bad option): one line."""


@dataclass(frozen=True)
class Scenario:
    """One recorded walk: WalkerParams overrides on the paper's section-4 defaults."""

    name: str
    label: str
    overrides: dict


def _period2_start(a: float) -> float:
    """x04 of (22) at gain ``a`` (c, beta of section 4): the lower point of the period-2 orbit."""
    return period2_points(WalkerParams(impulse_gain_a=a))[1]


SCENARIOS = {
    "period1_a117": Scenario("period1_a117", "linear plant, exact law, a = 117",
                             dict(plant="linear", torque_law="exact", impulse_gain_a=117.0)),
    "a120": Scenario("a120", "linear plant, exact law, a = 120 (the paper's period-2 case)",
                     dict(plant="linear", torque_law="exact", impulse_gain_a=120.0)),
    "period2_a119_75": Scenario(
        "period2_a119_75", "linear plant, exact law, a = 119.75, started on (22)'s x04",
        dict(plant="linear", torque_law="exact", impulse_gain_a=119.75,
             x0=float(_period2_start(119.75)))),
    "cubic_a117": Scenario("cubic_a117", "cubic plant (25), exact law, a = 117",
                           dict(plant="cubic", torque_law="exact", impulse_gain_a=117.0)),
}


def scenario_params(name: str) -> WalkerParams:
    return WalkerParams().replace(**SCENARIOS[name].overrides)


# -- reading a bag ----------------------------------------------------------------------------

@dataclass
class Walk:
    """A recorded walk in the paper's normalised units (time t_n, rates per t_n, u, p).

    ``t``, ``s`` (n x 4: theta, theta_dot, gamma, gamma_dot), ``k`` (step index) and ``kind``
    (0 step start, 1 swing sample, 2 heel strike, pre-impact) hold every joint state of the
    bag in time order; ``starts`` / ``strikes`` are the step starts and pre-impact states,
    ``u[k]`` / ``p[k]`` the commands of step k (NaN where none or non-finite).
    """

    path: str
    params: WalkerParams
    settings: dict
    t: np.ndarray
    s: np.ndarray
    k: np.ndarray
    kind: np.ndarray
    starts_t: np.ndarray
    starts: np.ndarray
    strikes_t: np.ndarray
    strikes: np.ndarray
    u: np.ndarray
    p: np.ndarray
    state: str
    message: str
    steps_walked: int
    fall_step: Optional[int]
    size_bytes: int
    message_count: int
    foot_x: np.ndarray = field(default=None)

    @property
    def x(self) -> np.ndarray:
        """x_k = theta_dot at every recorded step start."""
        return self.starts[:, 1]

    def segment(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(t, s) of step k: its start, swing samples and (if it struck) its pre-impact state."""
        m = self.k == k
        return self.t[m], self.s[m]

    @property
    def outcome(self) -> str:
        if self.state == "fell":
            return f"falls at step {self.fall_step}"
        if self.state == "done":
            return f"walks all {self.steps_walked} steps"
        return f"{self.state} after {self.steps_walked} steps"


def read_walk(path: str) -> Walk:
    """Decode a bag recorded by ``biped-walk run`` into a :class:`Walk` (model units).

    The bag is read by :func:`biped_sim.bag.walk.rebuild_walk` (every joint state kept: the
    figures draw the swing). ``u[i]`` is the torque stamped at step start ``i``, ``p[i]`` the
    impulse stamped at heel strike ``i`` (NaN where none).

    Raises
    ------
    FiguresError
        If the bag holds no step start (nothing was walked) or lacks its parameters record.
    """
    bag = open_bag(path)
    meta = bag.metadata.get(contract.PARAMETERS_RECORD)
    if meta is None:
        raise FiguresError(f"{path}: no biped_walker/parameters metadata "
                           "(not a biped-walk run bag)")
    rec = rebuild_walk(bag, required=(), samples=True)
    if not rec.start_ns.size:
        raise FiguresError(f"{path}: no step start on {contract.JOINT_STATES}: nothing was walked")
    params = rec.params
    walker_names = {s["name"] for s in specs(WalkerParams)}
    settings = {k: v for k, v in meta.items() if k not in walker_names}
    kind = rec.sample_kind
    t = rec.sample_ns.astype(float) * S_PER_NS / params.time_scale
    s = rec.sample_states
    # a strike belongs to the step before the start that shares its stamp: it sorts first
    k = np.cumsum(kind == KIND_START) - 1
    st_mask, sk_mask = kind == KIND_START, kind == KIND_STRIKE
    n_steps = int(st_mask.sum())
    u = values_at(rec.torque_ns, rec.torque_u, rec.start_ns)
    p = np.full(n_steps, np.nan)
    m = min(n_steps, rec.strike_ns.size)
    p[:m] = values_at(rec.impulse_ns, rec.impulse_p, rec.strike_ns[:m])
    strikes = s[sk_mask]
    foot = [0.0]
    for y in strikes:
        foot.append(kinematics.next_stance_foot(float(y[0]), float(y[2]), foot[-1],
                                                params.leg_length))
    final = rec.final
    state, message = (final["state"], final["message"]) if final else (
        "unknown", "no final status recorded")
    steps_walked = int(rec.final_values.get("steps_walked", strikes.shape[0]))
    fall_step = steps_walked if state == "fell" else None
    return Walk(path=path, params=params, settings=settings, t=t, s=s, k=k, kind=kind,
                starts_t=t[st_mask], starts=s[st_mask], strikes_t=t[sk_mask], strikes=strikes,
                u=u, p=p, state=state, message=message, steps_walked=steps_walked,
                fall_step=fall_step, size_bytes=bag.size_bytes,
                message_count=bag.message_count, foot_x=np.array(foot))


# -- recording --------------------------------------------------------------------------------

#: wall seconds a recorded walk's process may take (the paper's walks take 1-3 s; its own
#: guards end a stuck walk far sooner: startup_timeout, command_timeout, the loop's bound)
WALK_TIMEOUT_S = 900.0
#: runs of a walk whose process failed (a retry: the walks are deterministic)
WALK_ATTEMPTS = 2


def record(name: str, bag: str, steps: int, *, domain_id: int = 0, publish_rate: float = 100.0,
           marker_rate: float = 0.0, log: Callable[[str], None] = lambda s: sys.stderr.write(s + "\n")):
    """Walk scenario ``name`` through the ROS nodes, recording to ``bag``: one ``biped-walk
    run`` process (one process mode) per walk. CI once saw ``figures`` hang after a walk whose
    bag was complete, before the next walk's bag existed (the ROS 2 teardown of the
    in-process walk, or the next one's start); the console script bounds both (its teardown
    ends a hang with the walk's own exit code and every thread's stack, its loop's guard a
    stuck walk), so a hang costs one walk's process, never every figure after it. A process
    that fails without a walk's outcome is reported (its stderr's tail) and run once more."""
    from biped_sim.app.run import write_params_file
    settings = RunSettings(steps=steps, publish_rate=publish_rate, marker_rate=marker_rate)
    params_file = write_params_file({"**": {**scenario_params(name).as_dict(), **settings.as_dict()}})
    argv = [sys.executable, "-m", "biped_sim.app.cli", "run", "--params-file", params_file, "--bag", bag,
            "--overwrite", "--domain-id", str(domain_id), "--no-progress", "--json"]
    try:
        for attempt in range(1, WALK_ATTEMPTS + 1):
            why = _walk_process(argv, name)
            if not isinstance(why, str):
                return why
            log(f"figures: run {name}, attempt {attempt} of {WALK_ATTEMPTS}: {why}")
        raise FiguresError(f"run {name}: {why}")
    finally:
        os.unlink(params_file)


def _walk_process(argv: list[str], name: str):
    """One walk's process: its report (a RunReport of what it printed) when it walked (done,
    or fell), else why not (str)."""
    from biped_sim.app.run import RunReport
    try:
        r = subprocess.run(argv, capture_output=True, text=True, timeout=WALK_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return f"no end within {WALK_TIMEOUT_S:g} s (killed)"
    try:
        rep = json.loads(r.stdout)
    except ValueError:
        rep = None
    tail = r.stderr.strip().splitlines()[-12:]
    if not isinstance(rep, dict):
        return f"exit code {r.returncode}, no report; stderr: " + " | ".join(tail)
    if rep.get("state") not in ("done", "fell"):
        raise FiguresError(f"run {name}: {rep.get('state')} after {rep.get('steps_walked')} "
                           f"steps ({rep.get('message')})")
    if "stacks:" in r.stderr:               # a hung teardown, ended by the walk's bound
        sys.stderr.write(r.stderr)
    return RunReport(state=str(rep["state"]), steps_walked=int(rep.get("steps_walked") or 0),
                     message=str(rep.get("message") or ""), wall_s=float(rep.get("wall_s") or 0.0))


# -- drawing helpers ----------------------------------------------------------------------------

def _figure(w: float, h: float):
    from matplotlib.figure import Figure
    return Figure(figsize=(w, h), constrained_layout=True)


def _ptext(p: WalkerParams) -> str:
    return (f"a = {p.impulse_gain_a:g}, c = {p.impulse_offset_c:g}, beta = {p.strike_angle:g} rad, "
            f"m_H = {p.hip_mass:g} kg, l = {p.leg_length:g} m")


def _last_steps(w: Walk, n: int) -> list[int]:
    """The last ``n`` steps that struck (complete swings)."""
    done = w.strikes.shape[0]
    return list(range(max(0, done - n), done))


def _phase_plane(ax, w: Walk, ks: Sequence[int], *, colors=("tab:blue", "tab:red"),
                 parity: bool = False, label: bool = True, lw: float = 1.3, alpha: float = 1.0,
                 tag: str = "") -> None:
    """Paper style: solid = swing leg (gamma, gamma_dot), dashed = stance leg, dash-dot = impact."""
    for i, k in enumerate(ks):
        _, seg = w.segment(k)
        c_sw, c_st = colors
        if parity and k % 2:
            c_sw, c_st = "tab:green", "tab:purple"
        first = label and i == 0
        first_odd = label and parity and i == 1
        lab = (first or first_odd)
        suffix = (" (odd steps)" if k % 2 else " (even steps)") if parity else ""
        ax.plot(seg[:, 2], seg[:, 3], "-", color=c_sw, lw=lw, alpha=alpha,
                label=f"{tag}swing leg (gamma, gamma_dot){suffix}" if lab else None)
        ax.plot(seg[:, 0], seg[:, 1], "--", color=c_st, lw=lw, alpha=alpha,
                label=f"{tag}stance leg (theta, theta_dot){suffix}" if lab else None)
        if k + 1 < w.starts.shape[0]:
            pre, post = w.strikes[k], w.starts[k + 1]
            ax.plot([pre[2], post[0]], [pre[3], post[1]], "-.", color="0.35", lw=0.9, alpha=alpha,
                    label=f"{tag}heel strike (2)-(5): swing leg becomes stance"
                    if label and i == 0 else None)
            ax.plot([pre[0], post[2]], [pre[1], post[3]], "-.", color="0.65", lw=0.9, alpha=alpha,
                    label=f"{tag}heel strike: stance leg becomes swing"
                    if label and i == 0 else None)


def _guard_lines(ax, beta: float) -> None:
    for v, txt in ((-beta / 2, "-beta/2"), (beta / 2, "+beta/2")):
        ax.axvline(v, color="0.8", lw=0.8, zorder=0)
        ax.annotate(txt, (v, 1.0), xycoords=("data", "axes fraction"), fontsize=7, color="0.5",
                    ha="center", va="bottom")


def _time_series(axes, w: Walk, ks: Sequence[int], *, tag: str = "", ref: Optional[Walk] = None,
                 ref_ks: Optional[Sequence[int]] = None) -> None:
    """Rows: angles, rates, u_k and p_k (per step); ``ref`` drawn thin and grey underneath."""
    ax1, ax2, ax3 = axes
    if not ks:
        return
    t0 = w.starts_t[ks[0]]
    if ref is not None and ref_ks:
        r0 = ref.starts_t[ref_ks[0]]
        for j, k in enumerate(ref_ks):
            t, seg = ref.segment(k)
            lab = j == 0
            ax1.plot(t - r0, seg[:, 0], "-", color="0.6", lw=2.5, alpha=0.5,
                     label="linear plant (7), same law and a (theta, gamma)" if lab else None)
            ax1.plot(t - r0, seg[:, 2], "-", color="0.6", lw=2.5, alpha=0.5)
            ax2.plot(t - r0, seg[:, 1], "-", color="0.6", lw=2.5, alpha=0.5,
                     label="linear plant (7) (rates)" if lab else None)
            ax2.plot(t - r0, seg[:, 3], "-", color="0.6", lw=2.5, alpha=0.5)
    for j, k in enumerate(ks):
        t, seg = w.segment(k)
        lab = j == 0
        ax1.plot(t - t0, seg[:, 0], "--", color="tab:red", lw=1.2,
                 label=f"{tag}stance leg theta" if lab else None)
        ax1.plot(t - t0, seg[:, 2], "-", color="tab:blue", lw=1.2,
                 label=f"{tag}swing leg gamma" if lab else None)
        ax2.plot(t - t0, seg[:, 1], "--", color="tab:red", lw=1.2,
                 label=f"{tag}theta_dot" if lab else None)
        ax2.plot(t - t0, seg[:, 3], "-", color="tab:blue", lw=1.2,
                 label=f"{tag}gamma_dot" if lab else None)
    for ax in (ax1, ax2, ax3):
        for k in ks:
            ax.axvline(w.starts_t[k] - t0, color="0.85", lw=0.7, zorder=0)
    ax2.axhline(0.0, color="0.5", lw=0.6)
    # u_k constant over step k; p_k applied at the strike that ends step k
    edges = [w.starts_t[k] - t0 for k in ks] + [w.strikes_t[ks[-1]] - t0]
    uk = w.u[list(ks)]
    pk = np.array([w.p[k] for k in ks])
    ax3.stairs(uk, edges, baseline=None, color="tab:green", lw=1.4,
               label=f"hip torque u_k ({w.params.torque_law} law)")
    ax3b = ax3.twinx()
    ax3b.plot([w.strikes_t[k] - t0 for k in ks], pk, "v", color="tab:purple",
              ms=5, label="heel impulse p_k (6) at the strike")
    for axis, v in ((ax3, uk), (ax3b, pk)):     # tiny alternations must not fill the panel
        v = v[np.isfinite(v)]
        if v.size:
            mid, half = 0.5 * (v.max() + v.min()), 0.5 * (v.max() - v.min())
            half = max(1.15 * half, 0.02 * abs(mid), 1e-3)
            axis.set_ylim(mid - half, mid + half)
    ax3.set_ylabel("u_k", color="tab:green")
    ax3b.set_ylabel("p_k", color="tab:purple")
    h1, l1 = ax3.get_legend_handles_labels()
    h2, l2 = ax3b.get_legend_handles_labels()
    ax3.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper right")
    ax1.set_ylabel("angle [rad]")
    ax2.set_ylabel("rate [rad/t_n]")
    ax3.set_xlabel(f"normalised time t_n - t_n(step {ks[0]})  (t = t_n sqrt(l/g))")
    ax1.legend(fontsize=7, loc="upper right", ncol=2)
    ax2.legend(fontsize=7, loc="upper right", ncol=2)


def _steps_text(w: Walk, ks: Sequence[int]) -> str:
    return f"steps {ks[0]}-{ks[-1]} of {w.steps_walked}" if ks else "no complete step"


# -- the figures --------------------------------------------------------------------------------

def fig6(walks: dict, out: str, n_show: int = 4) -> None:
    w = walks["period1_a117"]
    p = w.params
    x01 = fixed_points(p)[0]
    ks = _last_steps(w, n_show)
    fig = _figure(8.5, 6.2)
    ax = fig.subplots()
    _phase_plane(ax, w, ks)
    _guard_lines(ax, p.strike_angle)
    b = p.strike_angle
    ax.plot([b / 2], [x01], "k*", ms=10,
            label=f"(15): step start (beta/2, x01 = {x01:.4f})")
    ax.plot([-b / 2], [math.cos(b) * x01], "kP", ms=8,
            label=f"(14): swing start (-beta/2, y01 = {math.cos(b) * x01:.4f}) "
            "(paper prints +0.1919)")
    ax.set_xlabel("angle [rad]")
    ax.set_ylabel("angular rate [rad/t_n]")
    ax.legend(fontsize=7, loc="best")
    ax.set_title(f"Fig 6 (ours): period-1 gait, phase plane from the bag, {_steps_text(w, ks)}\n"
                 f"linear plant (7), {p.torque_law} torque law, {_ptext(p)}; {w.outcome}",
                 fontsize=9)
    fig.savefig(out, dpi=130)


def fig7(walks: dict, out: str, n_show: int = 5) -> None:
    w = walks["period1_a117"]
    ks = _last_steps(w, n_show)
    fig = _figure(9, 7.5)
    axes = fig.subplots(3, 1, sharex=True, gridspec_kw=dict(height_ratios=[1.2, 1.2, 0.8]))
    _time_series(axes, w, ks)
    axes[0].set_title(f"Fig 7 (ours): period-1 gait, time series from the bag, "
                      f"{_steps_text(w, ks)}\nlinear plant (7), {w.params.torque_law} law, "
                      f"{_ptext(w.params)}; stance rate theta_dot < 0 throughout", fontsize=9)
    fig.savefig(out, dpi=130)


def fig8(walks: dict, out: str, n: int = 600, hybrid: bool = True) -> None:
    from biped_controller.laws import impulse, torque_law

    from biped_sim.theory import bifurcation
    base = WalkerParams(torque_law="exact")
    laws = dict(torque_law=torque_law("exact"), impulse_law=impulse) if hybrid else {}
    full = bifurcation.sweep(base, "a", np.linspace(0.5, 300.0, n), **laws)
    zoom = bifurcation.sweep(base, "a", np.linspace(112.0, 129.0, max(n // 2, 50)))
    a_p1, a_p2 = feasible_a_range(base)
    fig = _figure(10, 8.5)
    ax, axz = fig.subplots(2, 1, gridspec_kw=dict(height_ratios=[1.2, 1]))
    for axis, r in ((ax, full), (axz, zoom)):
        vals = r.values
        half = 0.5 * (vals[1] - vals[0])
        for j, (lo, hi) in enumerate(r.infeasible_ranges()):
            axis.axvspan(lo - half, hi + half, color="tab:red", alpha=0.12, lw=0,
                         label="infeasible: an orbit point x_k >= -beta/2 (cannot pass midstance)"
                         if j == 0 else None)
        for j, (lo, hi) in enumerate(r.escape_ranges()):
            axis.axvspan(lo - half, hi + half, color="0.5", alpha=0.25, lw=0,
                         label="map orbit escapes (no bounded gait)" if j == 0 else None)
        xs = np.repeat(vals, r.points.shape[1])
        ys = r.points.ravel()
        ok = np.isfinite(ys)
        axis.plot(xs[ok], ys[ok], ".", color="k", ms=1.0, mew=0)
        axis.plot([], [], ".", color="k", ms=4, label=f"stride map (13): last {r.points.shape[1]} "
                  f"of {r.settings['transient'] + r.points.shape[1]} iterates")
        if r.hybrid is not None:
            fall_v = [v for v, h in zip(vals, r.hybrid) if h["fell"]]
            axis.plot(fall_v, np.full(len(fall_v), 0.015), "|", color="tab:purple", ms=5,
                      transform=axis.get_xaxis_transform(),
                      label="reference walker (linear, exact law) falls at this a")
        axis.axhline(-r.x_crit, color="tab:red", lw=0.8, ls="--", label="x = -beta/2 ((16))")
        for o in r.onsets:
            if vals[0] <= o.value <= vals[-1]:
                axis.axvline(o.value, color="tab:blue", lw=0.6, ls=":")
                if o.index <= 3:
                    axis.annotate(f"a{o.index}={o.value:.4f}", (o.value, 0.98),
                                  xycoords=("data", "axes fraction"), rotation=90, va="top",
                                  ha="right", fontsize=7, color="tab:blue")
        axis.set_xlim(vals[0] - half, vals[-1] + half)
        axis.set_ylabel("x_k = theta_dot at step start [rad/t_n]")
    marks = (("period1_a117", "*", "tab:green"), ("a120", "X", "tab:orange"),
             ("period2_a119_75", "D", "tab:cyan"))
    for name, mk, col in marks:
        w = walks.get(name)
        if w is None:
            continue
        xk = w.x[-min(32, w.x.size):]
        for axis in (ax, axz):
            axis.plot(np.full(xk.size, w.params.impulse_gain_a), xk, mk, color=col, ms=6,
                      mfc="none", label=f"bag: last {xk.size} step starts, a = "
                      f"{w.params.impulse_gain_a:g} ({w.outcome})" if axis is axz else None)
    axz.axvline(a_p2, color="tab:orange", lw=0.8, ls="-.",
                label=f"period-2 walkable only for a1 < a < {a_p2:.4f}")
    axz.axvline(a_p1, color="tab:green", lw=0.8, ls="-.",
                label=f"period-1 orbit walkable (unstable past a1) to a = {a_p1:.3f}")
    axz.set_ylim(-0.232, -0.185)
    fin = full.points[np.isfinite(full.points)]
    ax.set_ylim(fin.min() - 0.02, fin.max() + 0.02)
    ax.legend(fontsize=7, loc="lower left")
    axz.legend(fontsize=7, loc="lower left")
    axz.set_xlabel("impulse gain a of (6)")
    ax.set_title("Fig 8 (ours): bifurcation diagram of the stride map (13) over a in (0, 300), "
                 f"c = {base.impulse_offset_c:g}, beta = {base.strike_angle:g} rad\n"
                 "period doubling a1, a2, a3 ... (Feigenbaum), but every orbit past a ~ 119.8 has "
                 "a step that cannot pass midstance (red)", fontsize=9)
    axz.set_title("zoom around a1 = 119.7092 with the recorded walks (markers)", fontsize=9)
    fig.savefig(out, dpi=130)


def _xk_panel(ax, w: Walk, title: str) -> None:
    p = w.params
    b = p.strike_angle
    kk = np.arange(w.x.size)
    ax.plot(kk, w.x, ".", ms=3, color="k", label="x_k from the bag (step starts)")
    ax.axhline(-b / 2, color="tab:red", ls="--", lw=0.9,
               label="x = -beta/2: a step from here cannot pass midstance")
    x03, x04 = period2_points(p)
    if math.isfinite(x03):
        ax.axhline(x03, color="tab:orange", ls=":", lw=0.9, label=f"(22) x03 = {x03:.5f}")
        ax.axhline(x04, color="tab:cyan", ls=":", lw=0.9, label=f"(22) x04 = {x04:.5f}")
    if w.state == "fell":
        ax.plot([w.x.size - 1], [w.x[-1]], "rx", ms=10, mew=2,
                label=f"step {w.fall_step}: no torque can make this step (falls)")
    ax.set_xlabel("step k")
    ax.set_ylabel("x_k [rad/t_n]")
    ax.legend(fontsize=6.5, loc="lower left")
    ax.set_title(title, fontsize=8.5)


def fig9(walks: dict, out: str, n_show: int = 6) -> None:
    wf, w2 = walks["a120"], walks["period2_a119_75"]
    fig = _figure(13, 9)
    (a1x, a2x), (b1, b2) = fig.subplots(2, 2, gridspec_kw=dict(height_ratios=[1.3, 1]))
    ks = _last_steps(wf, n_show)
    _phase_plane(a1x, wf, ks, parity=True)
    b = wf.params.strike_angle
    if wf.state == "fell":
        last = wf.starts[-1]
        a1x.plot([last[0]], [last[1]], "rx", ms=11, mew=2,
                 label=f"start of step {wf.fall_step}: theta_dot = {last[1]:.5f} "
                 f"> -beta/2 = {-b / 2:g}, falls back")
    _guard_lines(a1x, b)
    a1x.legend(fontsize=6.5, loc="lower left")
    a1x.set_xlabel("angle [rad]")
    a1x.set_ylabel("angular rate [rad/t_n]")
    x03, x04 = period2_points(wf.params)
    a1x.set_title(f"a = {wf.params.impulse_gain_a:g} (the paper's period-2 case): "
                  f"{_steps_text(wf, ks)}, {wf.outcome}\n(22) gives x03 = {x03:.5f} > -beta/2: "
                  "that step of the paper's gait cannot be walked\nthe walk from "
                  f"x0 = {wf.params.x0:g}: the slow step's stance leg nearly stops at midstance",
                  fontsize=8.5)
    ks2 = _last_steps(w2, 4)
    _phase_plane(a2x, w2, ks2, parity=True)
    _guard_lines(a2x, b)
    a2x.legend(fontsize=6.5, loc="lower left")
    a2x.set_xlabel("angle [rad]")
    y03, y04 = period2_points(w2.params)
    gmax = max(float(w2.segment(k)[1][:, 2].max()) for k in ks2) if ks2 else math.nan
    a2x.set_title(f"a = {w2.params.impulse_gain_a:g}: a period-2 gait that passes midstance, "
                  f"{_steps_text(w2, ks2)}, {w2.outcome}\n(22): x03 = {y03:.5f}, "
                  f"x04 = {y04:.5f}, both < -beta/2\nbut on the slow step the exact law swings "
                  f"the swing leg out to gamma = {gmax:.2f} rad", fontsize=8.5)
    _xk_panel(b1, wf, f"a = {wf.params.impulse_gain_a:g} from x0 = {wf.params.x0:g}: x_k "
              "wanders near the infeasible period-2 orbit")
    _xk_panel(b2, w2, f"a = {w2.params.impulse_gain_a:g} from x0 = x04: x_k alternates "
              "x04, x03 (period 2)")
    b1.set_ylim(min(wf.x.min(), x04) - 0.002, -0.19)
    fig.suptitle("Fig 9 (ours): period-2 gaits, phase planes from bags (linear plant (7), exact "
                 f"law, c = {wf.params.impulse_offset_c:g}, beta = {b:g} rad). Period-2 passes "
                 f"midstance only for {a1_of(wf.params):.4f} < a < "
                 f"{feasible_a_range(wf.params)[1]:.4f}",
                 fontsize=10)
    fig.savefig(out, dpi=130)


def fig10(walks: dict, out: str, n_show: int = 6) -> None:
    wf, w2 = walks["a120"], walks["period2_a119_75"]
    fig = _figure(14, 8)
    axes = fig.subplots(3, 2, sharex="col", gridspec_kw=dict(height_ratios=[1.2, 1.2, 0.8]))
    ksf = _last_steps(wf, n_show)
    ks2 = _last_steps(w2, n_show)
    _time_series(axes[:, 0], wf, ksf)
    _time_series(axes[:, 1], w2, ks2)
    axes[0, 0].set_title(f"a = {wf.params.impulse_gain_a:g}: {_steps_text(wf, ksf)}, "
                         f"{wf.outcome}", fontsize=9)
    axes[0, 1].set_title(f"a = {w2.params.impulse_gain_a:g} (period 2): {_steps_text(w2, ks2)}, "
                         f"{w2.outcome}", fontsize=9)
    fig.suptitle("Fig 10 (ours): time series of the period-2 case (linear plant (7), exact law, "
                 f"c = {wf.params.impulse_offset_c:g}, beta = {wf.params.strike_angle:g} rad): "
                 "step times alternate; at a = 120 the slow step gets slower until one cannot "
                 "be walked", fontsize=10)
    fig.savefig(out, dpi=130)


def _cubic_case(walks: dict, n_show: int):
    """Figs 11-12: the cubic walk, the linear one drawn grey beside it (if recorded), the
    steps shown; the title line they share."""
    w, lin = walks["cubic_a117"], walks.get("period1_a117")
    ks = _last_steps(w, n_show)
    head = f"{_steps_text(w, ks)}\n{w.params.torque_law} law, {_ptext(w.params)}"
    return w, lin, ks, head


def fig11(walks: dict, out: str, n_show: int = 4) -> None:
    w, lin, ks, head = _cubic_case(walks, n_show)
    fig = _figure(8.5, 6.2)
    ax = fig.subplots()
    if lin is not None:
        _phase_plane(ax, lin, _last_steps(lin, 1), colors=("0.6", "0.6"), lw=4.0, alpha=0.45,
                     tag="linear (7): ")
    _phase_plane(ax, w, ks)
    _guard_lines(ax, w.params.strike_angle)
    tau_c = np.diff(w.starts_t)[-1] if w.starts_t.size > 1 else math.nan
    tau_l = np.diff(lin.starts_t)[-1] if lin is not None and lin.starts_t.size > 1 else math.nan
    ax.legend(fontsize=7, loc="best")
    ax.set_xlabel("angle [rad]")
    ax.set_ylabel("angular rate [rad/t_n]")
    ax.set_title(f"Fig 11 (ours): cubic plant (25) limit cycle, phase plane from the bag, "
                 f"{head}; {w.outcome}\nstep time {tau_c:.4f} (linear: {tau_l:.4f}); x_k = "
                 f"{w.x[-1]:.6f} (linear {lin.x[-1] if lin is not None else math.nan:.6f}); "
                 "grey: the linear plant's gait", fontsize=8.5)
    fig.savefig(out, dpi=130)


def fig12(walks: dict, out: str, n_show: int = 5) -> None:
    w, lin, ks, head = _cubic_case(walks, n_show)
    fig = _figure(9, 7.5)
    axes = fig.subplots(3, 1, sharex=True, gridspec_kw=dict(height_ratios=[1.2, 1.2, 0.8]))
    _time_series(axes, w, ks, tag="cubic: ", ref=lin,
                 ref_ks=_last_steps(lin, n_show) if lin is not None else None)
    axes[0].set_title(f"Fig 12 (ours): cubic plant (25) limit cycle, time series from the bag, "
                      f"{head}; grey: the linear plant's gait", fontsize=9)
    fig.savefig(out, dpi=130)


def cobweb(walks: dict, out: str) -> None:
    names = [n for n in ("period1_a117", "period2_a119_75", "a120") if n in walks]
    fig = _figure(5.0 * len(names), 5.2)
    axes = np.atleast_1d(fig.subplots(1, len(names)))
    for ax, name in zip(axes, names):
        w = walks[name]
        p = w.params
        b = p.strike_angle
        xk = w.x
        lo = min(xk.min(), -b / 2) - 0.008
        hi = max(xk.max(), -b / 2) + 0.006
        xx = np.linspace(lo, hi, 300)
        ax.plot(xx, [stride_map(v, p) for v in xx], "-", color="tab:blue", lw=1.2,
                label="stride map (13) f1(x)")
        f2 = [stride_map(stride_map(v, p), p) for v in xx]
        ax.plot(xx, f2, "-", color="tab:cyan", lw=0.8, alpha=0.7, label="f1(f1(x)) (20)")
        ax.plot(xx, xx, "-", color="0.5", lw=0.8, label="x_{k+1} = x_k")
        ax.axvspan(-b / 2, hi, color="tab:red", alpha=0.1, lw=0,
                   label="x >= -beta/2: cannot pass midstance")
        from matplotlib.collections import LineCollection
        n = min(xk.size, 400)
        seq = xk[:n]
        segs = []
        for j in range(n - 1):      # vertical to the map, horizontal to the diagonal
            segs.append([(seq[j], seq[j]), (seq[j], seq[j + 1])])
            segs.append([(seq[j], seq[j + 1]), (seq[j + 1], seq[j + 1])])
        lc = LineCollection(segs, cmap="viridis", lw=0.6,
                            label=f"cobweb of the {'first ' if n < xk.size else ''}{n} recorded "
                            "steps (colour: step k)")
        lc.set_array(np.repeat(np.arange(n - 1), 2))
        ax.add_collection(lc)
        fig.colorbar(lc, ax=ax, shrink=0.7, pad=0.01, label="step k")
        ax.plot(xk[:-1], xk[1:], "k.", ms=3, label="bag: (x_k, x_{k+1}) on every step")
        if w.state == "fell":
            ax.plot([xk[-1]], [xk[-1]], "rx", ms=10, mew=2, label=f"falls at step {w.fall_step}")
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
        ax.set_aspect("equal")
        ax.set_xlabel("x_k [rad/t_n]")
        ax.set_ylabel("x_{k+1}")
        ax.legend(fontsize=6.5, loc="lower left")
        ax.set_title(f"a = {p.impulse_gain_a:g}, x0 = {p.x0:.5g}: {w.outcome}", fontsize=9)
    fig.suptitle("Return map from the bags (linear plant, exact law, c = -5.5, beta = 0.4 rad): "
                 "every recorded (x_k, x_{k+1}) lies on (13)", fontsize=10)
    fig.savefig(out, dpi=130)


def _draw_walker(ax, th: float, ga: float, fx: float, l: float, k: int, *, alpha: float = 1.0,
                 dx: float = 0.0) -> tuple[float, float]:
    """Stance leg foot->hip and swing leg hip->foot at ``(theta, gamma)``; leg A/B by parity."""
    leg_col = ("tab:blue", "tab:orange")    # leg A is the stance leg on even steps
    hx, hz = kinematics.hip(th, fx, l)
    sx, sz = kinematics.swing_foot(th, ga, fx, l)
    ax.plot([fx + dx, hx + dx], [0.0, hz], "-", color=leg_col[k % 2], lw=2.2, alpha=alpha)
    ax.plot([hx + dx, sx + dx], [hz, sz], "-", color=leg_col[(k + 1) % 2], lw=2.2, alpha=alpha)
    ax.plot([hx + dx], [hz], "o", color="k", ms=7, alpha=alpha)
    return hx, hz


def stick(walks: dict, out: str, n_steps: int = 3, per_step: int = 5, frames: int = 12) -> None:
    w = walks["period1_a117"]
    p = w.params
    l = p.leg_length
    done = w.strikes.shape[0]
    k_first = max(0, done - n_steps)
    ks = list(range(k_first, done))
    fig = _figure(13, 6.8)
    ax, axs = fig.subplots(2, 1, gridspec_kw=dict(height_ratios=[1.25, 1]))
    x_shift = w.foot_x[k_first]
    hip_path = []
    for k in ks:
        t, seg = w.segment(k)
        fx = w.foot_x[k] - x_shift
        hip_path += [kinematics.hip(row[0], fx, l) for row in seg]
        for j in np.unique(np.linspace(0, len(t) - 1, per_step).round().astype(int)):
            _draw_walker(ax, seg[j, 0], seg[j, 2], fx, l, k,
                         alpha=0.3 + 0.7 * j / max(len(t) - 1, 1))
    hp = np.array(hip_path)
    ax.plot(hp[:, 0], hp[:, 1], ":", color="0.3", lw=1.0, label="hip path")
    fx_all = w.foot_x[k_first:done + 1] - x_shift
    ax.plot(fx_all, np.zeros_like(fx_all), "k^", ms=7, label="footholds (heel strikes)")
    ax.axhline(0.0, color="0.3", lw=1.0)
    ax.plot([], [], "-", color="tab:blue", lw=2, label="leg A")
    ax.plot([], [], "-", color="tab:orange", lw=2, label="leg B")
    ax.set_aspect("equal")
    ax.set_ylim(-0.08, 1.12)
    ax.set_ylabel("z [m]")
    ax.set_xlabel("x [m] (walking direction)")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.set_title(f"chronophotograph in the world frame, {_steps_text(w, ks)}, {per_step} instants "
                 "per step (fainter = earlier)", fontsize=9)
    # film strip: equally spaced instants over the last two steps, one slot each
    ks2 = ks[-2:]
    t_lo, t_hi = w.starts_t[ks2[0]], w.strikes_t[ks2[-1]]
    spacing = 0.75
    for i, tq in enumerate(np.linspace(t_lo, t_hi, frames)):
        cand = np.flatnonzero(np.isin(w.k, ks2))
        j = int(cand[np.argmin(np.abs(w.t[cand] - tq))])
        k = int(w.k[j])
        fx = w.foot_x[k]
        hx, _ = kinematics.hip(w.s[j, 0], fx, l)
        dx = i * spacing - hx
        _draw_walker(axs, w.s[j, 0], w.s[j, 2], fx, l, k, dx=dx)
        axs.plot([i * spacing - 0.32, i * spacing + 0.32], [0, 0], "-", color="0.3", lw=1)
        axs.annotate(f"t_n={w.t[j] - t_lo:.2f}\nstep {k}", (i * spacing, -0.06), ha="center",
                     va="top", fontsize=7)
    axs.set_aspect("equal")
    axs.set_ylim(-0.25, 1.12)
    axs.set_xlim(-0.5, (frames - 1) * spacing + 0.5)
    axs.set_xticks([])
    axs.set_ylabel("z [m]")
    axs.set_title(f"film strip: {frames} equally spaced instants over steps {ks2[0]}-{ks2[-1]}, "
                  "each frame centred on the hip (the legs swap colours' roles at heel strike)",
                  fontsize=9)
    step_len = np.diff(w.foot_x)[-1] if w.foot_x.size > 1 else math.nan
    fig.suptitle(f"Stick figures of the period-1 gait from the bag (legs from kinematics.py): "
                 f"linear plant, {p.torque_law} law, {_ptext(p)}\nstep length {step_len:.4f} m = "
                 "2 l sin(beta/2); the swing foot passes slightly below the ground (the model "
                 "ignores scuffing)", fontsize=9.5)
    fig.savefig(out, dpi=130)


_DRAW: dict[str, Callable] = dict(fig6=fig6, fig7=fig7, fig8=fig8, fig9=fig9, fig10=fig10,
                                  fig11=fig11, fig12=fig12, cobweb=cobweb, stick=stick,
                                  cot=lambda walks, out: cost_of_transport(out),
                                  basins=lambda walks, out: basins_figure(out),
                                  mfpt_sigma=lambda walks, out: mfpt_figure("sigma", out),
                                  mfpt_map=lambda walks, out: mfpt_figure("map", out))


def mfpt_figure(kind: str, out: str) -> None:
    """MFPT against sigma_p or over (a, c) (no bag: :mod:`biped_sim.app.mfpt_figures`)."""
    from biped_sim.app.mfpt_figures import mfpt_map_figure, mfpt_sigma_figure
    (mfpt_sigma_figure if kind == "sigma" else mfpt_map_figure)(out)


def basins_figure(out: str) -> None:
    """The basins of attraction of the paper's gait (no bag: :func:`biped_sim.app.basins.figure`)."""
    from biped_sim.app.basins import figure
    figure(out)


def cost_of_transport(out: str) -> None:
    """The paper's gait's cost of transport over (a, c) (:func:`biped_sim.app.classics.
    paper_cost_map`), the speed of Garcia's gait at slope 0.009 as a contour, and the costs of
    Garcia's passive walker (gravity) and of Kuo's push-off walker at that speed."""
    from biped_sim.app.classics import family_costs, paper_cost_map
    a_vals, c_vals = np.linspace(40.0, 125.0, 171), np.linspace(-12.0, -1.0, 111)
    m = paper_cost_map(a_vals, c_vals)
    fam = family_costs()
    p = WalkerParams()
    fig = _figure(8.0, 5.2)
    ax = fig.add_subplot(1, 1, 1)
    from matplotlib.colors import LogNorm
    mesh = ax.pcolormesh(a_vals, c_vals, m["cost_of_transport"], shading="auto", cmap="viridis",
                         norm=LogNorm(vmin=1e-3, vmax=1e-1))
    fig.colorbar(mesh, ax=ax, label="mechanical cost of transport (positive work / (m_H g d))")
    cs = ax.contour(a_vals, c_vals, m["speed"], levels=[fam["speed"]], colors="white",
                    linestyles="--")
    ax.clabel(cs, fmt={fam["speed"]: f"v = {fam['speed']:.4f} sqrt(gl)"}, fontsize=8)
    ax.plot([p.impulse_gain_a], [p.impulse_offset_c], "r*", ms=12, label="the paper's a = 117, c = -5.5")
    at = m["cost_of_transport"][np.isfinite(m["cost_of_transport"])]
    here = paper_cost_map(np.array([p.impulse_gain_a]), np.array([p.impulse_offset_c]))
    ax.set_title("Cost of transport of the paper's period-1 gait (exact law; push-off + hip work, "
                 "m = 1 kg, m_H = 10 kg)\n"
                 f"on the dashed line its speed is that of Garcia's passive walker at slope 0.009 "
                 f"(cost {fam['garcia']:.5f}, gravity's work)\nand of Kuo's level push-off walker "
                 f"(c = {fam['kuo_c']:.4f}: cost {fam['kuo']:.5f}); the paper's gait (star): "
                 f"{here['cost_of_transport'][0, 0]:.5f} at speed {here['speed'][0, 0]:.5f}\nlog colour, {at.min():.4f} to {at.max():.3g}; white: "
                 "unstable (18) or cannot pass midstance (16)", fontsize=8)
    ax.set_xlabel("impulse gain a")
    ax.set_ylabel("impulse offset c")
    ax.legend(loc="lower left", fontsize=8)
    fig.savefig(out, dpi=110)


def make_figures(out: str, steps: int = 300, *, keep_bags: Optional[str] = None,
                 domain_id: int = 0, only: Optional[Sequence[str]] = None,
                 publish_rate: float = 100.0, fig8_n: int = 600,
                 log: Callable[[str], None] = lambda s: sys.stderr.write(s + "\n")) -> list[str]:
    """Record the scenarios the requested figures need, then draw them; the files written.

    Parameters
    ----------
    out : str
        Output folder (created if missing).
    steps : int
        Steps per recorded walk (the a = 120 walk falls at step 161, so it shows the fall only
        with ``steps >= 162``).
    keep_bags : str, optional
        Folder to keep the recorded bags in (``<scenario>.mcap``); default: a temporary folder.
    only : sequence of str, optional
        Figure names (keys of :data:`FIGURES`); default all.
    """
    names = list(FIGURES) if not only else list(only)
    bad = [n for n in names if n not in FIGURES]
    if bad:
        raise FiguresError(f"unknown figure(s) {', '.join(bad)}; accepted: {', '.join(FIGURES)}")
    if steps < 2:
        raise FiguresError(f"--steps {steps} is not accepted: at least 2 steps are needed")
    os.makedirs(out, exist_ok=True)
    needed = []
    for n in names:
        for sc in FIGURES[n][1]:
            if sc not in needed:
                needed.append(sc)
    tmp = None
    if keep_bags:
        os.makedirs(keep_bags, exist_ok=True)
        bag_dir = keep_bags
    else:
        tmp = tempfile.TemporaryDirectory(prefix="biped_figures_")
        bag_dir = tmp.name
    written = []
    try:
        walks: dict[str, Walk] = {}
        for i, sc in enumerate(needed, 1):
            t0 = time.monotonic()
            path = os.path.join(bag_dir, f"{sc}.mcap")
            rep = record(sc, path, steps, domain_id=domain_id, publish_rate=publish_rate, log=log)
            walks[sc] = read_walk(path)
            log(f"figures: bag {i}/{len(needed)} {sc}: {SCENARIOS[sc].label}: "
                f"{walks[sc].outcome} ({rep.wall_s:.1f} s, {walks[sc].message_count} messages)")
        for i, n in enumerate(names, 1):
            t0 = time.monotonic()
            path = os.path.join(out, FIGURES[n][0])
            if n == "fig8":
                fig8(walks, path, n=fig8_n)
            else:
                _DRAW[n](walks, path)
            written.append(path)
            log(f"figures: [{i}/{len(names)}] {path}: {FIGURES[n][2]} "
                f"({time.monotonic() - t0:.1f} s)")
    finally:
        if tmp is not None:
            tmp.cleanup()
    return written


