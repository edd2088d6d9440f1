"""``biped-walk analyze BAG``: the stride map of a recorded run, compared with the theory.

The walk is rebuilt by :func:`biped_sim.bag.walk.rebuild_walk` (one streaming pass over the bag,
a few floats kept per step; the swing samples of ``joint_states``, ``/clock`` and
``walker_markers`` are never stored; what each of ``x_k, y_k, tau_k, u_k, p_k`` is made of is
described there). Here, :func:`analyze` adds:

- the ``step_summary`` cross-check (:func:`summary_crosscheck`): the simulator's own per-step
  record against the rebuilt values, max differences per field in normalised units; nothing is
  taken from it;
- the fixed point, multiplier and period of ``x_k`` (:mod:`biped_sim.theory.fit`) and the
  closed forms (14), (18), (22) of the run's parameters (:func:`biped_sim.theory.closed_form.theory`).

How the run ended comes from the simulator's final ``diagnostics`` status; a bag truncated by a
SIGKILL (``Bag.recovered``) is analysed up to its last complete chunk and says so. The report
and the CLI handler are in :mod:`biped_sim.app.cli.analyze`, the plots in
:func:`biped_sim.app.plots.plot_analysis`.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

from biped_sim.bag import contract
from biped_sim.bag.walk import RecordedWalk, WalkError, rebuild_walk
from biped_sim.model.params import RunSettings, WalkerParams, coerce, specs
from biped_sim.model.units import NS_PER_S, S_PER_NS
from biped_sim.theory.fit import estimate_fixed_point, period_of

__all__ = ["Analysis", "analyze", "summary_crosscheck"]


@dataclass
class Analysis:
    """What :func:`analyze` found; :meth:`to_json` is ``biped-walk analyze --json``."""

    path: str
    params: WalkerParams
    settings: dict
    x: np.ndarray
    y: np.ndarray
    theta0: np.ndarray
    gamma0: np.ndarray
    tau: np.ndarray
    u: np.ndarray
    p: np.ndarray
    strike: np.ndarray
    x_last_source: str
    fit: dict
    period: dict
    theory: dict
    final: Optional[dict]
    fell: Optional[bool]
    fall_step: Optional[int]
    fall_reason: Optional[str]
    recovered: bool
    recovery_note: Optional[str]
    summary_crosscheck: Optional[dict]
    messages: int
    counts: dict
    notes: list = field(default_factory=list)
    #: the stretches of the walk between live updates of a walker parameter, each with its
    #: own parameters, theory and fit (:func:`parameter_segments`); one without updates
    segments: list = field(default_factory=list)
    #: :func:`biped_sim.app.noise_report.noise_report` of the walk
    noise: dict = field(default_factory=dict)
    #: the ground slope of every start row and each step's push work (None when off)
    walk_noise: tuple = (None, None)

    @property
    def steps(self) -> int:
        return int(self.tau.size)

    def energetics(self) -> dict[str, Any]:
        """:func:`biped_sim.model.energetics.walk_energetics` of the rebuilt walk, from the bag
        alone (the parameters of the bag's record: the first stretch's after a live update)."""
        from biped_sim.model.energetics import walk_energetics
        n = min(self.steps, self.x.size - 1)
        start = np.column_stack([self.theta0, self.x, self.gamma0, self.y])[:n + 1]
        slopes, work = self.walk_noise
        return walk_energetics(self.params, start, self.strike[:n], self.u[:n], self.p[:n],
                               self.tau[:n], slopes=None if slopes is None else slopes[:n + 1],
                               push_work=None if work is None else work[:n])

    def to_json(self) -> dict[str, Any]:
        th = self.theory
        fp, lam = self.fit["fixed_point"], self.fit["multiplier"]
        return dict(
            bag=self.path, steps=self.steps, x=self.x.tolist(), y=self.y.tolist(),
            theta0=self.theta0.tolist(), gamma0=self.gamma0.tolist(), tau=self.tau.tolist(),
            u=self.u.tolist(), p=self.p.tolist(), strike=self.strike.tolist(),
            x_last_source=self.x_last_source,
            tau_quantisation=S_PER_NS / self.params.time_scale,
            period=self.period["period"], period_detail=self.period,
            fixed_point_estimate=fp, multiplier_estimate=lam, fit=self.fit,
            fixed_point_minus_x01=(None if fp is None or th.get("x01") is None
                                   else fp - th["x01"]),
            multiplier_minus_lambda01=(None if lam is None or th.get("lambda01") is None
                                       else lam - th["lambda01"]),
            theory=th, fell=self.fell, fall_step=self.fall_step, fall_reason=self.fall_reason,
            final_status=self.final, recovered=self.recovered, recovery_note=self.recovery_note,
            summary_crosscheck=self.summary_crosscheck, parameters=self.params.as_dict(),
            settings=self.settings, messages=self.messages, counts=self.counts, notes=self.notes,
            segments=self.segments, energetics=self.energetics(), noise=self.noise)


def summary_crosscheck(w: RecordedWalk) -> tuple[Optional[dict], list[str]]:
    """The ``step_summary`` records against the rebuilt walk: (cross-check, notes).

    Per field of :data:`biped_sim.bag.contract.SUMMARY_FIELDS` (or the records' own labels),
    the largest ``|record - rebuilt|`` over the records whose step ``k`` was rebuilt, in
    normalised units (``t_start`` in s: the record's against the step-start stamp). None when
    the bag has no step_summary.
    """
    notes = []
    if w.summary_skipped:
        notes.append(f"{w.summary_skipped} step_summary records of another length were skipped")
    if w.summary is None:
        return None, notes
    params = w.params
    T = params.time_scale
    torque_unit = params.foot_mass * params.gravity * params.leg_length
    S = np.unique(w.start_ns)                  # the step-start stamps the steps were built on
    labels = (w.summary_labels[0].split(",") if w.summary_labels
              else list(contract.SUMMARY_FIELDS))
    col = {name: i for i, name in enumerate(labels)}
    ours = dict(t_start=None, x=w.x, y=w.y, tau=w.tau, u=w.u, P=w.p, theta0=w.theta0,
                gamma0=w.gamma0)
    scale = dict(t_start=1.0, x=T, y=T, tau=1.0 / T, u=1.0 / torque_unit, P=T,
                 theta0=1.0, gamma0=1.0)
    matched = 0
    per_field: dict[str, float] = {f: 0.0 for f in scale}
    for rec in w.summary:
        try:
            k = int(rec[col["k"]])
        except (KeyError, IndexError, ValueError):
            continue
        if not 0 <= k < w.steps:
            continue
        matched += 1
        for f, sc in scale.items():
            if f not in col:
                continue
            if f == "t_start":
                ref, got = S[k] / NS_PER_S, rec[col[f]]
            else:
                ref, got = float(ours[f][k]), rec[col[f]] * sc
            per_field[f] = max(per_field[f], abs(got - ref))
    diffs = {f: (v if matched else None) for f, v in per_field.items()}
    energy = _energy_crosscheck(w, col)
    cross = dict(records=len(w.summary), matched=matched, max_abs_diff=diffs,
                 units="normalised (t_start: s)", note=(
                     "tau differs by up to the 1 ns stamp quantisation / T; the others by "
                     "the SI round trip (ulps)"),
                 energy_max_abs_diff=energy, energy_units="SI (J, m, m/s)")
    return cross, notes


def _energy_crosscheck(w: RecordedWalk, col: dict[str, int]) -> Optional[dict[str, float]]:
    """The records' energetics (``contract.ENERGY_FIELDS``) against the same function on the
    rebuilt walk (:func:`biped_sim.model.energetics.summary_row`): the largest |difference| per
    field, SI; None for a bag recorded before they were on the wire."""
    from biped_sim.app.noise_report import push_work, walk_slopes
    from biped_sim.model.energetics import summary_row
    if not all(f in col for f in contract.ENERGY_FIELDS):
        return None
    slopes, work = walk_slopes(w), push_work(w)
    n = min(w.steps, w.x.size - 1)
    out = {f: 0.0 for f in contract.ENERGY_FIELDS}
    for rec in w.summary:
        k = int(rec[col["k"]])
        if not 0 <= k < n:
            continue
        start = (w.theta0[k], w.x[k], w.gamma0[k], w.y[k])
        nxt = (w.theta0[k + 1], w.x[k + 1], w.gamma0[k + 1], w.y[k + 1])
        kw = {}
        if slopes is not None or work is not None:
            kw = dict(slope=None if slopes is None else float(slopes[k]),
                      next_slope=None if slopes is None else float(slopes[k + 1]),
                      push_work=0.0 if work is None else float(work[k]))
        ref = summary_row(w.params, start, w.strike[k], nxt, float(w.u[k]), float(w.p[k]),
                          float(w.tau[k]), **kw)
        for f, r in zip(contract.ENERGY_FIELDS, ref):
            out[f] = max(out[f], abs(rec[col[f]] - r))
    return out


def analyze(path_or_bag) -> Analysis:
    """Stream the bag once, rebuild the walk and compare it with the theory.

    Raises
    ------
    BagError
        Not a readable bag, or (:class:`~biped_sim.bag.walk.WalkError`) no walk in it: no
        parameters record, a topic of :data:`~biped_sim.bag.walk.REQUIRED_TOPICS` missing, a
        message that cannot be decoded, no step start.
    """
    w = rebuild_walk(path_or_bag)
    if not w.start_ns.size:
        raise WalkError(f"{w.path}: no step-start joint_states message (empty effort); "
                        "nothing to analyse")
    cross, notes = summary_crosscheck(w)
    from biped_sim.theory.closed_form import theory_json   # scipy: imported when used
    th = theory_json(w.params)
    fit = estimate_fixed_point(w.x)
    per = period_of(w.x, fit=fit)
    settings = {k: w.other[k] for k in (s["name"] for s in specs(RunSettings)) if k in w.other}
    bag = w.bag
    updates, update_notes = recorded_updates(w)
    segments = parameter_segments(w, updates, theory_json)
    if len(segments) > 1:                    # the first segment's theory and fit up top
        th, fit = segments[0]["theory"], segments[0]["fit"]
        per = period_of(w.x[:segments[0]["to_step"] + 1], fit=fit)
    from biped_sim.app.noise_report import noise_report, push_work, walk_slopes
    return Analysis(
        noise=noise_report(w), walk_noise=(walk_slopes(w), push_work(w)),
        path=bag.path, params=w.params, settings=settings, x=w.x, y=w.y, theta0=w.theta0,
        gamma0=w.gamma0, tau=w.tau, u=w.u, p=w.p, strike=w.strike.reshape(-1, 4),
        x_last_source=w.x_last_source, fit=fit, period=per, theory=th, final=w.final,
        fell=w.fell, fall_step=w.fall_step, fall_reason=w.fall_reason,
        recovered=bag.recovered, recovery_note=bag.recovery_note, summary_crosscheck=cross,
        messages=w.messages, counts=dict(w.counts),
        notes=w.notes + notes + update_notes + bag.skipped, segments=segments)


def recorded_updates(w: RecordedWalk) -> tuple[list[tuple[int, str, dict]], list[str]]:
    """The live parameter updates of the bag (``biped_walker/parameter_updates``) as
    (step during which it came, node, values), and one note per update."""
    raw = w.bag.metadata.get(contract.PARAMETER_UPDATES_RECORD, {}).get("updates")
    if not raw:
        return [], []
    try:
        updates = json.loads(raw)
        out = []
        for u in updates:
            k = int(np.searchsorted(w.start_ns, int(u.get("stamp_ns", 0)), side="right")) - 1
            out.append((max(k, 0), str(u.get("node", "?")), dict(u.get("values", {}))))
    except (ValueError, TypeError, AttributeError):
        return [], [f"the {contract.PARAMETER_UPDATES_RECORD} record is not a list of updates: "
                    "ignored"]
    notes = [f"live update by {node} during step {k}: "
             + ", ".join(f"{n}={v!r}" for n, v in sorted(values.items()))
             + (f"; steps from {k + 1} are compared with the theory of the new parameters"
                if set(values) & WALKER_FIELDS else "") for k, node, values in out]
    return out, notes


WALKER_FIELDS = frozenset(s["name"] for s in specs(WalkerParams))


def live_update_notes(w: RecordedWalk) -> list[str]:
    """The notes of :func:`recorded_updates`."""
    return recorded_updates(w)[1]


def parameter_segments(w: RecordedWalk, updates, theory) -> list[dict[str, Any]]:
    """The walk cut at the live updates of a walker parameter: an update that came during
    step k applies from step k + 1 at the latest (the simulator takes it at the next step
    start; the controller at its next command, which may be step k's impulse, so step k
    may mix both), so each stretch [from_step, to_step] has one parameter set, and gets its
    theory (14), (18), (22) and its own return-map fit (issue 10: analyze compared the steps
    after ``impulse_gain_a`` 117 -> 118 with the theory of 117)."""
    cuts: list[tuple[int, WalkerParams]] = [(0, w.params)]
    for k, _node, values in sorted(updates, key=lambda u: u[0]):
        changed = {n: v for n, v in values.items() if n in WALKER_FIELDS}
        if not changed:
            continue
        try:
            params = cuts[-1][1].replace(**{n: coerce(n, v) for n, v in changed.items()})
        except ValueError:
            continue                     # refused by the nodes too: never took effect
        start = min(k + 1, w.steps)
        if start == cuts[-1][0]:
            cuts[-1] = (start, params)
        else:
            cuts.append((start, params))
    out = []
    for i, (start, params) in enumerate(cuts):
        last = i + 1 == len(cuts)
        end = (w.steps if last else cuts[i + 1][0]) - 1
        # the fit's pairs (x_k, x_k+1): not that of the step an update came in (it may mix)
        x = w.x[start:end + 2] if last else w.x[start:end + 1]
        out.append(dict(from_step=start, to_step=end, parameters=params.as_dict(),
                        theory=theory(params), fit=estimate_fixed_point(x)))
    return out
