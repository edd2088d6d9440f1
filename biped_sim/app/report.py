"""``biped-walk report BAG -o walk.html``: one self-contained HTML page of a recorded walk.

The page works offline: the data (JSON) and the script are embedded, nothing is fetched. It
holds an animated stick-figure player built from the bag's joint states (play, pause, scrub,
speed; the step number, the stance leg and the fall shown as they happen), x_k over k, the
return map with its cobweb and the stride map (13) of the theory, tau_k, u_k, p_k, the fixed
point and multiplier from the bag beside (14) and (18), the run's parameters and how it ended.

Decimation (so that a 10,000-step bag stays responsive): the player gets at most
:data:`MAX_FRAMES` frames, spread evenly over the steps (every step keeps its start and its
strike; the samples between are thinned to what the budget leaves, at least
:data:`MIN_PER_STEP` per step); positions are rounded to 0.1 mm. The per-step series (x_k,
tau_k, ...) are all kept: 10,000 points are cheap to draw on a canvas.

The plots are drawn by the page's own ~150 lines of canvas code rather than a vendored plotting
library: five line and scatter plots need axes, ticks and lines only, and the page stays a few
hundred kB for a 300-step bag (measured in the issue 11 note).
"""
from __future__ import annotations

import html
import math
import os
from importlib import resources
from typing import Any

import numpy as np

from biped_sim.app.cliutil import json_text
from biped_sim.model import kinematics

#: the most player frames embedded (a 10,000-step bag: 4 per step)
MAX_FRAMES = 40_000
#: frames per step kept at the least (its start and its strike)
MIN_PER_STEP = 2
#: decimals of the embedded positions (metres): 0.1 mm
DECIMALS = 4


def _frames(walk) -> dict[str, list]:
    """Player frames: time (s), step, stance foot x, hip (x, z), swing foot (x, z)."""
    k = walk.k
    n_steps = max(int(k.max()) + 1, 1) if k.size else 1
    per_step = max(MIN_PER_STEP, MAX_FRAMES // n_steps)
    keep = []
    for step in range(n_steps):
        idx = np.flatnonzero(k == step)
        if idx.size > per_step:
            idx = idx[np.unique(np.linspace(0, idx.size - 1, per_step).round().astype(int))]
        keep.append(idx)
    idx = np.concatenate(keep) if keep else np.zeros(0, dtype=int)
    l = walk.params.leg_length
    out: dict[str, list] = {n: [] for n in ("t", "k", "fx", "hx", "hz", "wx", "wz")}
    for j in idx:
        step = int(k[j])
        fx = float(walk.foot_x[min(step, walk.foot_x.size - 1)])
        theta, gamma = float(walk.s[j, 0]), float(walk.s[j, 2])
        hx, hz = kinematics.hip(theta, fx, l)
        wx, wz = kinematics.swing_foot(theta, gamma, fx, l)
        for name, v in zip(out, (walk.t[j] * walk.params.time_scale, step, fx, hx, hz, wx, wz)):
            out[name].append(round(float(v), DECIMALS) if name != "k" else int(v))
    out["decimated"] = bool(walk.t.size > idx.size)
    out["per_step"] = per_step
    return out


def _theory_map(analysis) -> dict[str, list]:
    """The stride map (13) f1 over the range of the walk's x_k (the cobweb's curve)."""
    from biped_sim.theory.closed_form import stride_map
    p = analysis.params
    if not p.paper_walker:                 # (13) is the paper's walker's map only
        return dict(x=[], y=[])
    x = analysis.x[np.isfinite(analysis.x)]
    lo = min(float(x.min()) if x.size else -0.25, -p.strike_angle / 2) - 0.01
    hi = max(float(x.max()) if x.size else -0.15, -p.strike_angle / 2) + 0.01
    xs, ys = [], []
    for v in np.linspace(lo, hi, 200):
        try:
            y = float(stride_map(float(v), p))
        except (ValueError, ZeroDivisionError, OverflowError):
            continue
        if math.isfinite(y):
            xs.append(float(v))
            ys.append(y)
    return dict(x=xs, y=ys)


def report_data(path: str) -> dict[str, Any]:
    """Everything the page shows, as plain JSON (raises BagError for a bag that cannot be
    analysed)."""
    from biped_sim.app.analysis import analyze
    from biped_sim.app.figures import read_walk
    a = analyze(path)
    walk = read_walk(path)
    j = a.to_json()
    keep = ("bag", "steps", "x", "tau", "u", "p", "period", "fixed_point_estimate",
            "multiplier_estimate", "theory", "fell", "fall_step", "fall_reason", "final_status",
            "recovered", "recovery_note", "parameters", "settings", "notes", "segments", "noise")
    data = {k: j.get(k) for k in keep}
    data["theory"] = {k: v for k, v in (j.get("theory") or {}).items()
                      if k in ("x01", "lambda01", "a1", "x03", "x04", "tau01", "u01", "p01")}
    data["segments"] = [dict(from_step=s["from_step"], to_step=s["to_step"],
                             a=s["parameters"]["impulse_gain_a"], x01=s["theory"].get("x01"),
                             fit=s["fit"]["fixed_point"]) for s in (data["segments"] or [])]
    data["bag"] = os.path.basename(path)
    data["frames"] = _frames(walk)
    data["map"] = _theory_map(a)
    data["leg_length"] = a.params.leg_length
    return data


def render(data: dict[str, Any]) -> str:
    """The page: the template with the data embedded (``</`` escaped inside the script)."""
    template = resources.files("biped_sim.app").joinpath("report_template.html").read_text("utf-8")
    payload = json_text(data).replace("</", "<\\/")
    return (template.replace("__TITLE__", html.escape(f"biped walk: {data['bag']}"))
            .replace("__DATA__", payload))


def write_report(path: str, out: str) -> int:
    """Write the report of bag ``path`` to ``out``; its size in bytes."""
    text = render(report_data(path))
    with open(out, "w", encoding="utf-8") as f:
        f.write(text)
    return len(text.encode("utf-8"))


__all__ = ["report_data", "render", "write_report", "MAX_FRAMES"]
