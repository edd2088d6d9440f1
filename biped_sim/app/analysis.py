"""``biped-walk analyze BAG``: the stride map of a recorded run, rebuilt from the raw topics.

One streaming pass over the bag (:func:`biped_sim.bag.reader.iter_messages`, one chunk in memory at a
time). Only per-step scalars are kept (a few floats per step, keyed by stamp); the swing samples
of ``joint_states``, ``/clock`` and ``walker_markers`` are never stored (markers and clock are not
even read). What is reconstructed, per step ``k`` (``msg_configs/topics.yaml``):

- the step start ``A_k = (theta0, x_k, gamma0, y_k)``: the ``joint_states`` message with an
  empty ``effort`` array (stamp ``S_k``; step 0 stamp 0), rates converted back to the paper's
  normalised units with the bag's own parameters (``w_n = w T``, ``T = sqrt(l/g)``,
  :mod:`biped_sim.model.units`);
- ``u_k``: ``hip_torque_cmd`` stamped ``S_k``, ``effort[0]`` [N m] / (m g l);
- the pre-impact state: ``heel_strike``, the first strike stamped after ``S_k`` (stamp ``H_k``);
- ``tau_k = (H_k - S_k) / T``. Stamps are integer nanoseconds, each rounded from the
  simulator's float sim time, so ``tau_k`` carries up to 1 ns of quantisation error in
  seconds, i.e. ``1e-9 / T`` normalised (3.13e-9 at l = 1 m, g = 9.8 m/s^2);
- ``p_k``: ``heel_impulse_cmd`` stamped ``H_k``, ``vector.x`` [N s] times ``T``;
- ``x_{k+1}`` is the next step start (stamped ``H_k``). After the last completed step of a run
  the simulator publishes no further start state, so the last ``x``/``y`` are the impact map
  (3)-(4) applied to that step's ``heel_strike`` and ``heel_impulse_cmd`` (``x_last_source``).

``step_summary`` is decoded only to cross-check (max differences per field, normalised units);
nothing is taken from it. How the run ended comes from the simulator's final ``diagnostics``
status (state done / fell / timeout / stopped, message ``"step k: reason"``). A bag truncated by
a SIGKILL (``Bag.recovered``) is analysed up to its last complete chunk and says so.

CDR decoding: a small hand-written little-endian CDR parser for the four types read
(``JointState``, ``Vector3Stamped``, ``Float64MultiArray``, ``DiagnosticArray``); it is several
times faster than ``rclpy.serialization.deserialize_message`` (``scripts/bench_analysis.py``
measures both) and needs no ROS. ``tests/test_analysis.py`` checks it against rclpy.

Fixed point and multiplier from the data (:func:`estimate_fixed_point`)
-----------------------------------------------------------------------
A least-squares fit of the return map ``x_{k+1} = b0 + b1 e_k + b2 e_k^2``, ``e_k = x_k - xc``,
over the pairs of the last half of the walk (at least 8 pairs when there are that many;
``xc`` = the window's mean x_k), then ``x*`` = the root of ``b0 + b1 e + b2 e^2 = xc + e``
nearest the window and the multiplier ``b1 + 2 b2 e*``: the slope of ``x_{k+1} - x*`` against
``x_k - x*`` at ``x*``, with the curvature taken into account (a straight line through points at
distance ``d`` biases ``x*`` by about ``f'' d^2 / (2 (1 - lambda))``, 1e-9 after 200 steps at
a = 117). The stride map (13) is quadratic, so on a walk that follows it the fit is exact up to
the data's round-off. With fewer than 4 distinct pairs (or a rank-deficient window, e.g. a walk
sitting on its fixed point) the fit is linear or impossible and says so (``fit.method``).
Standard errors come from the residuals (``fit.stderr_*``).

Period detection: :func:`biped_sim.theory.bifurcation.detect_period` on the last ``PERIOD_TAIL``
values of ``x``: the smallest ``p`` whose residuals ``|x_{k+p} - x_k|`` are all
``<= PERIOD_TOL max(1, max|x|)`` ("settled"), or shrink geometrically in every phase
(log-linear fit, correlation < -0.999: "converging", e.g. the slow alternating approach at
``lambda01 = -0.977`` that would otherwise read as period 2); a tail whose distance to the
fitted fixed point shrinks geometrically (correlation of log|x_k - x*| with k < -0.99) with a
fitted ``|multiplier| < 1`` is period 1 "converging" first; else ``aperiodic``.
"""
from __future__ import annotations

import json
import math
import os
import struct
import sys
from array import array
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

from biped_sim.bag import contract
from biped_sim.bag.walk import walker_parameters
from biped_sim.model.params import RunSettings, WalkerParams, specs
from biped_sim.bag.reader import Bag, iter_messages, open_bag
from biped_sim.bag.format import BagError

__all__ = ["AnalysisError", "Analysis", "analyze", "estimate_fixed_point", "period_of",
           "parse_joint_state", "parse_vector3_stamped",
           "parse_float64_multiarray", "parse_diagnostic_array", "PERIOD_TOL", "PERIOD_TAIL"]

PARAMETERS_RECORD = contract.PARAMETERS_RECORD
RUN_RECORD = "biped_walker/run"
PERIOD_TOL = 1e-6      # relative to max(1, max|x|), as biped-walk bifurcation's default --tol
PERIOD_TAIL = 64       # x values examined for the period
FINAL_STATES = contract.FINAL_STATES
NS = 1_000_000_000


class AnalysisError(Exception):
    """A bag that cannot be analysed; ``str()`` is one user-facing line."""


# -- CDR (little endian, XCDR1 as rmw_fastrtps writes it) --------------------------------------
# Alignment is relative to the byte after the 4-byte encapsulation header; with that origin at 4,
# 4-byte alignment of the relative offset is 4-byte alignment of the absolute one, and 8-byte
# alignment means ``off % 8 == 4``.

_U32 = struct.Struct("<I").unpack_from
_STAMP = struct.Struct("<iI").unpack_from
_D3 = struct.Struct("<3d").unpack_from
_DOUBLES: dict[int, Any] = {}


def _doubles(n: int):
    s = _DOUBLES.get(n)
    if s is None:
        s = _DOUBLES[n] = struct.Struct(f"<{n}d").unpack_from
    return s


def _check_le(d) -> None:
    if len(d) < 16 or d[1] != 1:
        raise ValueError("not little-endian plain CDR (encapsulation "
                         f"{bytes(d[:4]).hex() if len(d) >= 4 else 'missing'})")


def _string(d, off: int) -> tuple[str, int]:
    off += (-off) & 3
    (n,) = _U32(d, off)
    off += 4
    if n == 0 or off + n > len(d):
        raise ValueError("bad string length")
    return bytes(d[off:off + n - 1]).decode("utf-8"), off + n


def _header(d) -> tuple[int, int]:
    """(stamp ns, offset after header.frame_id)."""
    sec, nsec = _STAMP(d, 4)
    (n,) = _U32(d, 12)
    return sec * NS + nsec, 16 + n


def parse_joint_state(d, want_values: bool = True):
    """``(stamp_ns, position, velocity, effort)`` of a CDR ``sensor_msgs/JointState``.

    With ``want_values=False`` only the stamp and ``len(effort)`` are returned as
    ``(stamp_ns, None, None, n_effort)`` (the arrays are skipped, not unpacked).
    """
    _check_le(d)
    stamp, off = _header(d)
    off += (-off) & 3
    (n,) = _U32(d, off)
    off += 4
    for _ in range(n):
        (m,) = _U32(d, off)
        off += 4 + m
        off += (-off) & 3
    out = []
    for _ in range(3):
        off += (-off) & 3
        (m,) = _U32(d, off)
        off += 4
        if m:
            if off & 7 != 4:
                off += 4
            if off + 8 * m > len(d):
                raise ValueError("array runs past the message")
            out.append(_doubles(m)(d, off) if want_values else m)
            off += 8 * m
        else:
            out.append(() if want_values else 0)
    if not want_values:
        return stamp, None, None, out[2]
    return stamp, out[0], out[1], out[2]


def parse_vector3_stamped(d) -> tuple[int, float, float, float]:
    """``(stamp_ns, x, y, z)`` of a CDR ``geometry_msgs/Vector3Stamped``."""
    _check_le(d)
    stamp, off = _header(d)
    off += (-off) & 3
    if off & 7 != 4:
        off += 4
    x, y, z = _D3(d, off)
    return stamp, x, y, z


def parse_float64_multiarray(d) -> tuple[list[str], tuple]:
    """``(dim labels, data)`` of a CDR ``std_msgs/Float64MultiArray``."""
    _check_le(d)
    (n,) = _U32(d, 4)
    off = 8
    labels = []
    for _ in range(n):
        label, off = _string(d, off)
        off += (-off) & 3
        off += 8                               # size, stride
        labels.append(label)
    off += (-off) & 3
    off += 4                                   # data_offset
    (m,) = _U32(d, off)
    off += 4
    if m and off & 7 != 4:
        off += 4
    if off + 8 * m > len(d):
        raise ValueError("array runs past the message")
    return labels, _doubles(m)(d, off) if m else ()


def parse_diagnostic_array(d) -> tuple[int, list[dict]]:
    """``(stamp_ns, [ {level, name, message, hardware_id, values: {key: value}} ])``."""
    _check_le(d)
    stamp, off = _header(d)
    off += (-off) & 3
    (n,) = _U32(d, off)
    off += 4
    out = []
    for _ in range(n):
        level = d[off]
        off += 1
        name, off = _string(d, off)
        message, off = _string(d, off)
        hw, off = _string(d, off)
        off += (-off) & 3
        (m,) = _U32(d, off)
        off += 4
        values = {}
        for _ in range(m):
            k, off = _string(d, off)
            v, off = _string(d, off)
            values[k] = v
        out.append(dict(level=level, name=name, message=message, hardware_id=hw, values=values))
    return stamp, out


# -- parameters ---------------------------------------------------------------------------------

# -- estimates ----------------------------------------------------------------------------------

def estimate_fixed_point(x, min_pairs: int = 8) -> dict[str, Any]:
    """Fixed point and multiplier of the return map ``x_k -> x_{k+1}`` from an orbit.

    See the module docstring. Returns ``dict(fixed_point, multiplier, method, pairs, window,
    residual_rms, stderr_fixed_point, stderr_multiplier)``; the estimates are None when the
    window cannot determine them.
    """
    x = np.asarray(x, dtype=float)
    out: dict[str, Any] = dict(fixed_point=None, multiplier=None, method="none", pairs=0,
                               window=None, residual_rms=None, stderr_fixed_point=None,
                               stderr_multiplier=None)
    n = x.size - 1
    if n < 2 or not np.all(np.isfinite(x)):
        out["method"] = "none: fewer than 2 steps (or non-finite x)"
        return out
    m = min(n, max(n // 2, min_pairs))
    xs, xn = x[n - m:n], x[n - m + 1:]
    out["pairs"], out["window"] = int(m), [int(n - m), int(n)]
    xc = float(np.mean(xs))
    e = xs - xc
    h = float(np.max(np.abs(e)))
    if h <= 1e-14 * max(1.0, abs(xc)):
        out["method"] = "none: the window's x_k do not vary (the orbit sits on its fixed point)"
        if float(np.max(np.abs(xn - xs))) <= 1e-14 * max(1.0, abs(xc)):
            out.update(fixed_point=float(xn[-1]), method="none: x_k constant; fixed point = "
                       "last x_k, multiplier undetermined")
        return out
    for deg in ((2, 1) if m >= 4 else (1,)):
        z = e / h
        A = np.vander(z, deg + 1, increasing=True)
        coef, _res, rank, _sv = np.linalg.lstsq(A, xn, rcond=None)
        if rank < deg + 1:
            continue
        b = coef / h ** np.arange(deg + 1)            # in powers of e
        resid = xn - A @ coef
        dof = m - (deg + 1)
        s2 = float(resid @ resid) / dof if dof > 0 else math.nan
        cov = np.linalg.pinv(A.T @ A) * s2 / np.outer(h ** np.arange(deg + 1),
                                                      h ** np.arange(deg + 1))
        if deg == 2 and b[2] != 0.0:
            # b2 e^2 + (b1 - 1) e + (b0 - xc) = 0, root nearest e = 0 (stable form)
            qa, qb, qc = b[2], b[1] - 1.0, b[0] - xc
            disc = qb * qb - 4.0 * qa * qc
            if disc < 0.0:
                continue
            q = -0.5 * (qb + math.copysign(math.sqrt(disc), qb))
            roots = [r for r in (q / qa, qc / q if q != 0.0 else math.inf) if math.isfinite(r)]
            es = min(roots, key=abs)
            lam = b[1] + 2.0 * b[2] * es
            g_lam = np.array([0.0, 1.0, 2.0 * es])
        else:
            if deg == 2 or b[1] == 1.0:
                continue
            es = (b[0] - xc) / (1.0 - b[1])
            lam = b[1]
            g_lam = np.array([0.0, 1.0])
        # x* solves F(e*, b) = 0 with F = sum b_i e^i - xc - e: de*/db_i = -e*^i / (lam - 1)
        g_x = -(es ** np.arange(deg + 1)) / (lam - 1.0)
        se_x = math.sqrt(max(float(g_x @ cov @ g_x), 0.0)) if math.isfinite(s2) else None
        se_l = math.sqrt(max(float(g_lam @ cov @ g_lam), 0.0)) if math.isfinite(s2) else None
        out.update(fixed_point=float(xc + es), multiplier=float(lam),
                   method=("quadratic" if deg == 2 else "linear") + " least squares of x_{k+1} "
                   "on x_k over the last pairs",
                   residual_rms=float(math.sqrt(float(resid @ resid) / m)),
                   stderr_fixed_point=se_x, stderr_multiplier=se_l)
        return out
    out["method"] = "none: the window does not determine a fit"
    return out


def _converging_to(pts: np.ndarray, x_star: float) -> bool:
    """``|x_k - x*|`` shrinks geometrically over ``pts`` (log-linear fit, correlation < -0.99)."""
    e = np.abs(pts - x_star)
    if pts.size < 6 or not np.all(e > 0.0) or e[-1] >= e[0]:
        return False
    j = np.arange(e.size, dtype=float)
    le = np.log(e)
    if np.std(le) == 0.0:
        return False
    return float(np.corrcoef(j, le)[0, 1]) < -0.99


def period_of(x, tail: int = PERIOD_TAIL, tol: float = PERIOD_TOL,
              fit: Optional[dict] = None) -> dict[str, Any]:
    """Period of the tail of ``x``: see the module docstring.

    With ``fit`` (:func:`estimate_fixed_point`), a tail whose distance to the fitted fixed point
    shrinks geometrically with ``|multiplier| < 1`` is period 1 "converging" before
    :func:`~biped_sim.theory.bifurcation.detect_period` is asked (whose phase-wise test can read a
    short alternating approach as a converging 2-cycle).
    """
    from biped_sim.theory.bifurcation import detect_period
    pts = np.asarray(x, dtype=float)[-tail:]
    out: dict[str, Any] = dict(period="aperiodic", status="aperiodic", tail=int(pts.size),
                               tol=tol, points=None, max_residual=None)
    if pts.size < 4:
        out.update(period="unknown", status="too few steps")
        return out
    p = detect_period(pts, tol)
    if p != 1 and fit and fit.get("multiplier") is not None and abs(fit["multiplier"]) < 1.0 \
            and _converging_to(pts, fit["fixed_point"]):
        p = 1
    if p is None:
        return out
    r = np.abs(pts[p:] - pts[:-p])
    big = max(1.0, float(np.max(np.abs(pts))))
    out.update(period=int(p), status="settled" if float(np.max(r)) <= tol * big else "converging",
               points=sorted(float(v) for v in pts[-p:]), max_residual=float(np.max(r)))
    return out


# -- the pass over the bag ----------------------------------------------------------------------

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

    @property
    def steps(self) -> int:
        return int(self.tau.size)

    def to_json(self) -> dict[str, Any]:
        th = self.theory
        fp, lam = self.fit["fixed_point"], self.fit["multiplier"]
        return dict(
            bag=self.path, steps=self.steps, x=self.x.tolist(), y=self.y.tolist(),
            theta0=self.theta0.tolist(), gamma0=self.gamma0.tolist(), tau=self.tau.tolist(),
            u=self.u.tolist(), p=self.p.tolist(), strike=self.strike.tolist(),
            x_last_source=self.x_last_source,
            tau_quantisation=1e-9 / self.params.time_scale,
            period=self.period["period"], period_detail=self.period,
            fixed_point_estimate=fp, multiplier_estimate=lam, fit=self.fit,
            fixed_point_minus_x01=(None if fp is None or th.get("x01") is None
                                   else fp - th["x01"]),
            multiplier_minus_lambda01=(None if lam is None or th.get("lambda01") is None
                                       else lam - th["lambda01"]),
            theory=th, fell=self.fell, fall_step=self.fall_step, fall_reason=self.fall_reason,
            final_status=self.final, recovered=self.recovered, recovery_note=self.recovery_note,
            summary_crosscheck=self.summary_crosscheck, parameters=self.params.as_dict(),
            settings=self.settings, messages=self.messages, counts=self.counts, notes=self.notes)


def _topic_key(name: str) -> str:
    return name.lstrip("/")


def _table(ns: array, values: array, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Stamps sorted, values ``(n, width)`` in that order; a repeated stamp keeps its last."""
    t = np.frombuffer(ns, dtype=np.int64) if len(ns) else np.empty(0, dtype=np.int64)
    v = (np.frombuffer(values, dtype=float) if len(values) else np.empty(0)).reshape(-1, width)
    order = np.argsort(t, kind="stable")
    t, v = t[order], v[order]
    last = np.append(t[1:] != t[:-1], True) if t.size else np.empty(0, dtype=bool)
    return t[last], v[last]


class _Lookup:
    """``get(stamp)`` of one value per stamp from :func:`_table` (binary search)."""

    def __init__(self, t: np.ndarray, v: np.ndarray):
        self.t, self.v = t, v[:, 0]

    def get(self, key: int) -> Optional[float]:
        i = int(np.searchsorted(self.t, key))
        return float(self.v[i]) if i < self.t.size and self.t[i] == key else None


_NEEDED = (contract.JOINT_STATES, contract.HEEL_STRIKE, contract.HIP_TORQUE_CMD, contract.HEEL_IMPULSE_CMD)
_READ = _NEEDED + (contract.STEP_SUMMARY, contract.DIAGNOSTICS)


def analyze(path_or_bag) -> Analysis:
    """Stream the bag once and rebuild the walk; raises :class:`BagError` / :class:`AnalysisError`."""
    bag = path_or_bag if isinstance(path_or_bag, Bag) else open_bag(path_or_bag)
    params, other = walker_parameters(bag)
    types = {_topic_key(t): i.type for t, i in bag.topics.items()}
    expected = {t.name.lstrip("/"): t.type for t in contract.topics()}
    missing = [t for t in _NEEDED if t not in types]
    if missing:
        raise AnalysisError(f"{bag.path}: no {', '.join(missing)} topic(s); accepted: a bag of "
                            "the biped_walker contract (msg_configs/topics.yaml), with "
                            + ", ".join(_NEEDED))
    for t in _READ:
        if t in types and types[t] != expected[_topic_key(t)]:
            raise AnalysisError(f"{bag.path}: topic {t} has type {types[t]}; the contract "
                                f"says {expected[_topic_key(t)]}")
    wanted = [name for name in bag.topics if _topic_key(name) in _READ]
    T = params.time_scale
    torque_unit = params.foot_mass * params.gravity * params.leg_length
    # per-step scalars in flat typed arrays (8 bytes a value, no Python objects per step)
    starts_ns, starts_v = array("q"), array("d")
    torque_ns, torque_v = array("q"), array("d")
    strike_ns, strike_v = array("q"), array("d")
    imp_ns, imp_v = array("q"), array("d")
    summaries = array("d")
    summary_width: Optional[int] = None
    summary_skipped = 0
    summary_labels: Optional[list[str]] = None
    final: Optional[dict] = None
    counts = {t: 0 for t in _READ}
    notes: list[str] = []
    JS, HS, TQ, IM, SU, DG = (f for f in _READ)
    pjs = parse_joint_state
    n = 0
    topic = ""
    try:
        for topic, _type, _log, _pub, d in iter_messages(bag, wanted):
            n += 1
            key = topic[1:] if topic[:1] == "/" else topic
            if key == JS:
                stamp, _, _, ne = pjs(d, False)
                if ne == 0:
                    stamp, pos, vel, _ = pjs(d)
                    starts_ns.append(stamp)
                    starts_v.extend((pos[0], vel[0] * T, pos[1], vel[1] * T))
            elif key == HS:
                stamp, pos, vel, _ = pjs(d)
                strike_ns.append(stamp)
                strike_v.extend((pos[0], vel[0] * T, pos[1], vel[1] * T))
            elif key == TQ:
                stamp, _, _, eff = pjs(d)
                torque_ns.append(stamp)
                torque_v.append(eff[0] / torque_unit if len(eff) == 1 else math.nan)
            elif key == IM:
                stamp, px, _, _ = parse_vector3_stamped(d)
                imp_ns.append(stamp)
                imp_v.append(px * T)
            elif key == SU:
                labels, data = parse_float64_multiarray(d)
                summary_labels = labels
                if summary_width is None:
                    summary_width = len(data)
                if len(data) == summary_width and summary_width:
                    summaries.extend(data)
                else:
                    summary_skipped += 1
            elif key == DG:
                _stamp, statuses = parse_diagnostic_array(d)
                for st in statuses:
                    if st["name"] == contract.SIMULATOR_NODE and st["values"].get("state") in FINAL_STATES:
                        final = dict(state=st["values"]["state"], message=st["message"],
                                     step=st["values"].get("step"), level=st["level"])
            counts[key] += 1
    except (ValueError, struct.error, IndexError, UnicodeDecodeError) as exc:
        raise AnalysisError(f"{bag.path}: message {n} on {topic} cannot be decoded as CDR "
                            f"({exc})") from None

    # -- assemble the steps: S_0 < H_0 = S_1 < H_1 = ... ----------------------------------
    S, starts_t = _table(starts_ns, starts_v, 4)
    H, strikes_t = _table(strike_ns, strike_v, 4)
    torques = _Lookup(*_table(torque_ns, torque_v, 1))
    impulses = _Lookup(*_table(imp_ns, imp_v, 1))
    if not len(S):
        raise AnalysisError(f"{bag.path}: no step-start joint_states message (empty effort); "
                            "nothing to analyse")
    nS, nH = int(S.size), int(H.size)
    A = np.empty((nS + 1, 4))                  # step starts (theta0, x, gamma0, y)
    taus, us, ps = np.empty(nS), np.empty(nS), np.empty(nS)
    pre = np.empty((nS, 4))
    hi = 0
    x_last_source = "joint_states step start"
    beta = params.strike_angle
    cb = math.cos(beta)
    steps = 0
    for k in range(nS):
        s_ns = int(S[k])
        A[k] = starts_t[k]
        hi += int(np.searchsorted(H[hi:], s_ns, side="right"))
        u = torques.get(s_ns)
        if u is None or not math.isfinite(u) or hi >= nH:
            break                              # the step was not completed
        h_ns = int(H[hi])
        if k + 1 < nS and int(S[k + 1]) < h_ns:
            notes.append(f"step {k}: a step start at {int(S[k + 1])} ns precedes its heel "
                         f"strike {h_ns} ns; stopped there")
            break
        p = impulses.get(h_ns)
        if p is None:
            break
        taus[k] = (h_ns - s_ns) / NS / T
        us[k] = u
        ps[k] = p
        pre[k] = strikes_t[hi]
        steps = k + 1
        if k + 1 < nS:
            if int(S[k + 1]) != h_ns:
                notes.append(f"step {k + 1}: start stamp {int(S[k + 1])} ns differs from the "
                             f"heel strike {h_ns} ns")
        else:
            v = strikes_t[hi]
            thd = cb * float(v[1]) + params.impulse_scale * p          # impact map (3)
            A[k + 1] = (v[2], thd, v[0], cb * thd)                     # (2), (4)
            x_last_source = ("impact map (3)-(4) on the last heel_strike and heel_impulse_cmd "
                             "(no step-start message follows the last completed step)")
    A = A[:steps + 1]
    x, ys, th0, ga0 = A[:, 1].copy(), A[:, 3].copy(), A[:, 0].copy(), A[:, 2].copy()
    tau, us, ps, pre = taus[:steps].copy(), us[:steps].copy(), ps[:steps].copy(), pre[:steps].copy()

    # -- how it ended ------------------------------------------------------------------------
    fell = fall_step = fall_reason = None
    if final is not None:
        fell = final["state"] == "fell"
        if fell:
            fall_reason = final["message"]
            try:
                fall_step = int(final["step"])
            except (TypeError, ValueError):
                fall_step = None
        if final.get("step") not in (None, "") and str(steps) != str(final["step"]):
            notes.append(f"the final status names step {final['step']}; {steps} steps were "
                         "reconstructed")
    else:
        notes.append("no final simulator status in the bag: how the run ended is unknown")

    # -- cross-check against step_summary ---------------------------------------------------
    cross = None
    if summary_skipped:
        notes.append(f"{summary_skipped} step_summary records of another length were skipped")
    if summary_width:
        summaries = np.frombuffer(summaries, dtype=float).reshape(-1, summary_width)
        labels = (summary_labels[0].split(",") if summary_labels else list(contract.SUMMARY_FIELDS))
        col = {name: i for i, name in enumerate(labels)}
        ours = dict(t_start=None, x=x, y=np.array(ys), tau=tau, u=np.array(us), P=np.array(ps),
                    theta0=np.array(th0), gamma0=np.array(ga0))
        scale = dict(t_start=1.0, x=T, y=T, tau=1.0 / T, u=1.0 / torque_unit, P=T,
                     theta0=1.0, gamma0=1.0)
        diffs: dict[str, Optional[float]] = {}
        matched = 0
        per_field: dict[str, float] = {f: 0.0 for f in scale}
        for rec in summaries:
            try:
                k = int(rec[col["k"]])
            except (KeyError, IndexError, ValueError):
                continue
            if not 0 <= k < steps:
                continue
            matched += 1
            for f, sc in scale.items():
                if f not in col:
                    continue
                if f == "t_start":
                    ref = S[k] / NS
                    got = rec[col[f]]
                else:
                    ref = float(ours[f][k])
                    got = rec[col[f]] * sc
                per_field[f] = max(per_field[f], abs(got - ref))
        diffs = {f: (v if matched else None) for f, v in per_field.items()}
        cross = dict(records=len(summaries), matched=matched, max_abs_diff=diffs,
                     units="normalised (t_start: s)", note=(
                         "tau differs by up to the 1 ns stamp quantisation / T; the others by "
                         "the SI round trip (ulps)"))

    from biped_sim.theory.closed_form import theory
    th = theory(params).to_json()
    fit = estimate_fixed_point(x)
    per = period_of(x, fit=fit)
    settings = {k: other[k] for k in (s["name"] for s in specs(RunSettings)) if k in other}
    return Analysis(
        path=bag.path, params=params, settings=settings, x=x, y=np.array(ys),
        theta0=np.array(th0), gamma0=np.array(ga0), tau=tau, u=np.array(us), p=np.array(ps),
        strike=np.array(pre).reshape(-1, 4), x_last_source=x_last_source, fit=fit, period=per,
        theory=th, final=final, fell=fell, fall_step=fall_step, fall_reason=fall_reason,
        recovered=bag.recovered, recovery_note=bag.recovery_note, summary_crosscheck=cross,
        messages=n, counts={k: v for k, v in counts.items()}, notes=notes)


# -- output -------------------------------------------------------------------------------------
