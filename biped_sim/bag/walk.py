"""A recorded walk rebuilt from a bag: the one reconstruction (analysis, figures, replay checks, tests).

:func:`rebuild_walk` streams the bag once (:func:`biped_sim.bag.reader.iter_messages`, one
chunk in memory at a time), decodes with :mod:`biped_sim.bag.cdr` (no rclpy) and keeps flat
typed arrays only: a few floats per step, plus, when asked (``samples=True``, for figures),
every joint state. Values are converted back to the paper's normalised units with the bag's own
parameters (``T = sqrt(l/g)``, :mod:`biped_sim.model.units`): rates ``w_n = w T``, torque
``u = tau / (m g l)``, impulse ``p = P T``. What is rebuilt, per step ``k``
(``msg_configs/topics.yaml``):

- the step start ``A_k = (theta0, x_k, gamma0, y_k)``: the ``joint_states`` message with an
  empty ``effort`` array (stamp ``S_k``; step 0 stamp 0);
- ``u_k``: ``hip_torque_cmd`` stamped ``S_k``, ``effort[0]``;
- the pre-impact state: ``heel_strike``, the first strike stamped after ``S_k`` (stamp ``H_k``);
- ``tau_k = (H_k - S_k) / T``. Stamps are integer nanoseconds, each rounded from the
  simulator's float sim time, so ``tau_k`` carries up to 1 ns of quantisation error in
  seconds, i.e. ``1e-9 / T`` normalised (3.13e-9 at l = 1 m, g = 9.8 m/s^2);
- ``p_k``: ``heel_impulse_cmd`` stamped ``H_k``, ``vector.x``;
- under noise (the record's ``noise_*``, :mod:`biped_sim.model.noise`) ``u_k`` and ``p_k`` are
  what the plant applied: the torque on the ``heel_strike``'s effort (``strike_u``, the
  simulator's own word), the command plus its draw for the impulse (the first parameters
  record's noise: a live update of ``noise_impulse`` is not followed); the commands are
  ``u_cmd``, ``p_cmd``;
- ``x_{k+1}`` is the next step start (stamped ``H_k``). After the last completed step of a run
  the simulator publishes no further start state, so the last ``x``/``y`` are the impact map
  (3)-(4) applied to that step's ``heel_strike`` and ``heel_impulse_cmd`` (``x_last_source``).

How the run ended comes from the simulator's last final ``diagnostics`` status (state done /
fell / timeout / stopped, message ``"step k: reason"``). ``step_summary`` records are kept as
they are (for a cross-check; nothing is taken from them). A bag truncated by a SIGKILL
(``Bag.recovered``) is rebuilt up to its last complete chunk.

:func:`recorded_parameters` / :func:`walker_parameters` are the single reader of the
``biped_walker/parameters`` record.
"""
from __future__ import annotations

import math
import os
from array import array
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence, Union

import numpy as np

from biped_sim.bag import cdr, contract
from biped_sim.bag.format import BagError
from biped_sim.bag.reader import Bag, iter_messages, open_bag
from biped_sim.model.impact import impact
from biped_sim.model.noise import stream
from biped_sim.model.params import WalkerParams, specs
from biped_sim.model.units import NS_PER_S

__all__ = ["WalkError", "RecordedWalk", "rebuild_walk", "check_topics", "recorded_parameters",
           "walker_parameters", "value_at", "values_at", "REQUIRED_TOPICS", "READ_TOPICS",
           "KIND_START", "KIND_SAMPLE", "KIND_STRIKE"]

#: the topics a walk cannot be rebuilt without (contract keys)
REQUIRED_TOPICS = (contract.JOINT_STATES, contract.HEEL_STRIKE, contract.HIP_TORQUE_CMD,
                   contract.HEEL_IMPULSE_CMD)
#: every topic :func:`rebuild_walk` reads (``/clock`` and ``walker_markers`` are never read)
READ_TOPICS = REQUIRED_TOPICS + (contract.STEP_SUMMARY, contract.DIAGNOSTICS)
#: ``RecordedWalk.sample_kind`` values: a step start, a swing sample, a heel strike (pre-impact)
KIND_START, KIND_SAMPLE, KIND_STRIKE = 0, 1, 2
_KIND_RANK = np.array([1, 2, 0])    # at one stamp: the strike, then the next step's start


class WalkError(BagError):
    """A bag that holds no walk we can rebuild; ``str()`` is one user-facing line."""


def recorded_parameters(bag: Bag) -> dict[str, Any]:
    """The ``biped_walker/parameters`` record of a bag, values decoded (``{}`` when absent)."""
    return contract.decode_parameters(bag.metadata.get(contract.PARAMETERS_RECORD) or {})


def walker_parameters(bag: Bag) -> tuple[WalkerParams, dict[str, Any]]:
    """The walker parameters of the run (metadata ``biped_walker/parameters``) and the rest."""
    rec = bag.metadata.get(contract.PARAMETERS_RECORD)
    if not rec:
        raise WalkError(f"{bag.path}: no '{contract.PARAMETERS_RECORD}' metadata record, so the SI "
                            "values cannot be converted to the paper's units; accepted: bags "
                            "recorded by biped-walk run")
    names = {s["name"] for s in specs(WalkerParams)}
    walker: dict[str, Any] = {}
    other: dict[str, Any] = {}
    for k, val in recorded_parameters(bag).items():
        (walker if k in names else other)[k] = val
    try:
        return WalkerParams.from_mapping(walker), other
    except (ValueError, TypeError) as exc:
        raise WalkError(f"{bag.path}: bad '{contract.PARAMETERS_RECORD}' record: {exc}") from None


@dataclass
class RecordedWalk:
    """A walk rebuilt from a bag, in the paper's normalised units (see the module docstring).

    Per message (sorted by stamp; equal stamps in file order): ``start_ns`` / ``starts``
    (n x 4: theta, theta_dot, gamma, gamma_dot) every step start, ``strike_ns`` / ``strikes``
    every pre-impact state, ``torque_ns`` / ``torque_u`` every ``u`` (NaN unless one finite-size
    effort), ``impulse_ns`` / ``impulse_p`` every ``p``. Per completed step ``k < steps``:
    ``tau``, ``u``, ``p`` (what the plant applied), ``u_cmd``, ``p_cmd`` (the commands),
    ``strike`` (steps x 4); per step start ``k <= steps``: ``x``, ``y``,
    ``theta0``, ``gamma0``. With ``samples=True``, ``sample_ns`` / ``sample_kind`` /
    ``sample_states`` hold every joint state (:data:`KIND_START`, :data:`KIND_SAMPLE`,
    :data:`KIND_STRIKE`) sorted by stamp, a strike before the start that shares its stamp.
    """

    bag: Bag
    params: WalkerParams
    other: dict              # the record's entries that are not WalkerParams fields, decoded
    start_ns: np.ndarray
    starts: np.ndarray
    strike_ns: np.ndarray
    strikes: np.ndarray
    strike_u: np.ndarray     # the torque the plant applied, from each heel_strike's effort
    torque_ns: np.ndarray
    torque_u: np.ndarray
    impulse_ns: np.ndarray
    impulse_p: np.ndarray
    summary: Optional[np.ndarray]            # step_summary records (n x width), None if none
    summary_labels: Optional[list]           # the last record's dim labels
    summary_skipped: int                     # records of another width than the first
    final: Optional[dict]                    # dict(state, message, step, level) of the status
    final_values: dict                       # its key/value pairs
    messages: int                            # messages read (of READ_TOPICS)
    counts: dict                             # per contract topic key, in READ_TOPICS order
    steps: int = 0                           # completed steps (see the class docstring)
    x: Optional[np.ndarray] = None
    y: Optional[np.ndarray] = None
    theta0: Optional[np.ndarray] = None
    gamma0: Optional[np.ndarray] = None
    tau: Optional[np.ndarray] = None
    u: Optional[np.ndarray] = None
    p: Optional[np.ndarray] = None
    u_cmd: Optional[np.ndarray] = None       # the controller's commands (u, p: what the plant
    p_cmd: Optional[np.ndarray] = None       # applied, the same without noise)
    strike: Optional[np.ndarray] = None
    x_last_source: str = "joint_states step start"
    fell: Optional[bool] = None
    fall_step: Optional[int] = None
    fall_reason: Optional[str] = None
    notes: list = field(default_factory=list)
    sample_ns: Optional[np.ndarray] = None
    sample_kind: Optional[np.ndarray] = None
    sample_states: Optional[np.ndarray] = None

    @property
    def path(self) -> str:
        return self.bag.path


def _key(topic: str) -> str:
    return topic[1:] if topic[:1] == "/" else topic


def check_topics(bag: Bag, required: Sequence[str] = REQUIRED_TOPICS) -> None:
    """WalkError unless ``bag`` has every ``required`` topic and the contract's type on each read."""
    types = {_key(t): i.type for t, i in bag.topics.items()}
    missing = [t for t in required if t not in types]
    if missing:
        raise WalkError(f"{bag.path}: no {', '.join(missing)} topic(s); accepted: a bag of "
                        "the biped_walker contract (msg_configs/topics.yaml), with "
                        + ", ".join(required))
    expected = {_key(t.name): t.type for t in contract.topics()}
    for t in READ_TOPICS:
        if t in types and types[t] != expected[t]:
            raise WalkError(f"{bag.path}: topic {t} has type {types[t]}; the contract "
                            f"says {expected[t]}")


class _Streams:
    """The flat typed arrays one pass over the bag fills (8 bytes a value, no objects per step)."""

    def __init__(self):
        self.starts_ns, self.starts_v = array("q"), array("d")
        self.strike_ns, self.strike_v = array("q"), array("d")
        self.torque_ns, self.torque_v = array("q"), array("d")
        self.imp_ns, self.imp_v = array("q"), array("d")
        self.sample_ns, self.sample_v = array("q"), array("d")
        self.summaries = array("d")
        self.summary_width: Optional[int] = None
        self.summary_labels: Optional[list] = None
        self.summary_skipped = 0
        self.final: Optional[dict] = None
        self.final_values: dict = {}
        self.counts = {t: 0 for t in READ_TOPICS}
        self.messages = 0

    def summary(self, d) -> None:
        labels, data = cdr.parse_float64_multiarray(d)
        self.summary_labels = labels
        if self.summary_width is None:
            self.summary_width = len(data)
        if len(data) == self.summary_width and self.summary_width:
            self.summaries.extend(data)
        else:
            self.summary_skipped += 1

    def diagnostics(self, d) -> None:
        _stamp, statuses = cdr.parse_diagnostic_array(d)
        for st in statuses:
            values = st["values"]
            if st["name"] == contract.SIMULATOR_NODE and values.get("state") in contract.FINAL_STATES:
                self.final = dict(state=values["state"], message=st["message"],
                                  step=values.get("step"), level=st["level"])
                self.final_values = values


def _read(bag: Bag, params: WalkerParams, samples: bool) -> _Streams:
    """One pass over the bag's READ_TOPICS into :class:`_Streams` (see the module docstring)."""
    out = _Streams()
    T = params.time_scale
    torque_unit = params.foot_mass * params.gravity * params.leg_length
    JS, HS, TQ, IM, SU, DG = READ_TOPICS
    pjs = cdr.parse_joint_state
    counts = out.counts
    n = 0
    topic = ""
    wanted = [name for name in bag.topics if _key(name) in READ_TOPICS]
    try:
        for topic, _type, _log, _pub, d in iter_messages(bag, wanted):
            n += 1
            key = topic[1:] if topic[:1] == "/" else topic
            if key == JS:
                if samples:
                    stamp, pos, vel, eff = pjs(d)
                    ne = len(eff)
                    out.sample_ns.append(stamp)
                    out.sample_v.extend((KIND_SAMPLE if ne else KIND_START,
                                         pos[0], vel[0] * T, pos[1], vel[1] * T))
                else:
                    stamp, _, _, ne = pjs(d, False)
                    if ne == 0:
                        stamp, pos, vel, _ = pjs(d)
                if ne == 0:
                    out.starts_ns.append(stamp)
                    out.starts_v.extend((pos[0], vel[0] * T, pos[1], vel[1] * T))
            elif key == HS:
                stamp, pos, vel, eff = pjs(d)
                out.strike_ns.append(stamp)
                out.strike_v.extend((pos[0], vel[0] * T, pos[1], vel[1] * T,
                                     eff[1] / torque_unit if len(eff) == 2 else math.nan))
                if samples:
                    out.sample_ns.append(stamp)
                    out.sample_v.extend((KIND_STRIKE, pos[0], vel[0] * T, pos[1], vel[1] * T))
            elif key == TQ:
                stamp, _, _, eff = pjs(d)
                out.torque_ns.append(stamp)
                out.torque_v.append(eff[0] / torque_unit if len(eff) == 1 else math.nan)
            elif key == IM:
                stamp, px, _, _ = cdr.parse_vector3_stamped(d)
                out.imp_ns.append(stamp)
                out.imp_v.append(px * T)
            elif key == SU:
                out.summary(d)
            elif key == DG:
                out.diagnostics(d)
            counts[key] += 1
    except cdr.DECODE_ERRORS as exc:
        raise WalkError(f"{bag.path}: message {n} on {topic} cannot be decoded as CDR "
                        f"({exc})") from None
    out.messages = n
    return out


def _flat(ns: array, values: array, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Stamps (int64) and values ``(n, width)`` of typed arrays, in file order."""
    t = np.frombuffer(ns, dtype=np.int64) if len(ns) else np.empty(0, dtype=np.int64)
    v = (np.frombuffer(values, dtype=float) if len(values) else np.empty(0)).reshape(-1, width)
    return t, v


def _sorted(ns: array, values: array, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Stamps sorted (stable: equal stamps keep file order), values ``(n, width)`` along."""
    t, v = _flat(ns, values, width)
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def _last_per_stamp(t: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Of sorted stamps ``t``, one entry per stamp: a repeated stamp keeps its last."""
    last = np.append(t[1:] != t[:-1], True) if t.size else np.empty(0, dtype=bool)
    return t[last], v[last]


def value_at(t: np.ndarray, v: np.ndarray, key: int) -> Optional[float]:
    """The value stamped ``key`` (the last of equal stamps) of sorted ``t``; None if none."""
    i = int(np.searchsorted(t, key, side="right")) - 1
    return float(v[i]) if i >= 0 and t[i] == key else None


def values_at(t: np.ndarray, v: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """:func:`value_at` of every stamp in ``keys``; NaN where none."""
    keys = np.asarray(keys, dtype=np.int64)
    i = np.searchsorted(t, keys, side="right") - 1
    ok = i >= 0
    ok[ok] = t[i[ok]] == keys[ok]
    out = np.full(keys.shape, np.nan)
    out[ok] = v[i[ok]]
    return out


def _assemble(w: RecordedWalk) -> None:
    """The completed steps ``S_0 < H_0 = S_1 < H_1 = ...`` of ``w`` (module docstring)."""
    S, starts_t = _last_per_stamp(w.start_ns, w.starts)
    H, strikes_t = _last_per_stamp(w.strike_ns, np.column_stack([w.strikes, w.strike_u]))
    noise = stream(w.params, 0)
    nS, nH = int(S.size), int(H.size)
    A = np.empty((nS + 1, 4))                  # step starts (theta0, x, gamma0, y)
    taus, us, ps, applied = np.empty(nS), np.empty(nS), np.empty(nS), np.empty((nS, 2))
    pre = np.empty((nS, 4))
    T = w.params.time_scale
    hi = steps = 0
    for k in range(nS):
        s_ns = int(S[k])
        A[k] = starts_t[k]
        hi += int(np.searchsorted(H[hi:], s_ns, side="right"))
        u = value_at(w.torque_ns, w.torque_u, s_ns)
        if u is None or not math.isfinite(u) or hi >= nH:
            break                              # the step was not completed
        h_ns = int(H[hi])
        if k + 1 < nS and int(S[k + 1]) < h_ns:
            w.notes.append(f"step {k}: a step start at {int(S[k + 1])} ns precedes its heel "
                           f"strike {h_ns} ns; stopped there")
            break
        p = value_at(w.impulse_ns, w.impulse_p, h_ns)
        if p is None:
            break
        taus[k] = (h_ns - s_ns) / NS_PER_S / T
        us[k], ps[k], pre[k] = u, p, strikes_t[hi, :4]
        u_plant = strikes_t[hi, 4]      # the simulator's word (a live noise update included)
        if not math.isfinite(u_plant):  # a bag without it
            u_plant = u if noise is None else noise.torque(u, k)
        applied[k] = (u_plant, p if noise is None else noise.impulse(p, k))
        steps = k + 1
        if k + 1 < nS:
            if int(S[k + 1]) != h_ns:
                w.notes.append(f"step {k + 1}: start stamp {int(S[k + 1])} ns differs from the "
                               f"heel strike {h_ns} ns")
        else:
            A[k + 1] = impact(np.asarray(strikes_t[hi, :4], dtype=float), applied[k, 1],
                              w.params)                       # (2)-(4), in step k's frame
            w.x_last_source = ("impact map (3)-(4) on the last heel_strike and heel_impulse_cmd "
                               "(no step-start message follows the last completed step)")
    A = A[:steps + 1] if nS else A[:0]
    w.steps = steps
    w.theta0, w.x, w.gamma0, w.y = (A[:, i].copy() for i in range(4))
    w.tau, w.u_cmd, w.p_cmd, w.strike = (taus[:steps].copy(), us[:steps].copy(),
                                         ps[:steps].copy(), pre[:steps].copy())
    w.u, w.p = applied[:steps, 0].copy(), applied[:steps, 1].copy()


def _outcome(w: RecordedWalk) -> None:
    """fell / fall_step / fall_reason from the final simulator status, with notes."""
    final = w.final
    if final is None:
        w.notes.append("no final simulator status in the bag: how the run ended is unknown")
        return
    w.fell = final["state"] == "fell"
    if w.fell:
        w.fall_reason = final["message"]
        try:
            w.fall_step = int(final["step"])
        except (TypeError, ValueError):
            w.fall_step = None
    if final.get("step") not in (None, "") and str(w.steps) != str(final["step"]):
        w.notes.append(f"the final status names step {final['step']}; {w.steps} steps were "
                       "reconstructed")


def rebuild_walk(bag: Union[Bag, str, os.PathLike], *, required: Sequence[str] = REQUIRED_TOPICS,
                 samples: bool = False) -> RecordedWalk:
    """Stream ``bag`` once and rebuild its walk (see the module docstring).

    Parameters
    ----------
    bag : Bag or path
        An opened bag (:func:`biped_sim.bag.reader.open_bag`) or the path of one.
    required : sequence of str
        Contract topic keys the bag must have (default :data:`REQUIRED_TOPICS`; ``()`` accepts
        a bag that lacks some: their arrays are empty).
    samples : bool
        Also keep every joint state (``sample_*``), e.g. to draw the swing.

    Returns
    -------
    RecordedWalk
        With ``steps == 0`` and empty arrays when the bag holds no step start.

    Raises
    ------
    BagError
        The file is not a readable bag (:func:`~biped_sim.bag.reader.open_bag`).
    WalkError
        No (or a bad) parameters record, a required topic missing, a topic of another type
        than the contract's, or a message that cannot be decoded.
    """
    if not isinstance(bag, Bag):
        bag = open_bag(bag)
    params, other = walker_parameters(bag)
    check_topics(bag, required)
    raw = _read(bag, params, samples)
    start_ns, starts = _sorted(raw.starts_ns, raw.starts_v, 4)
    strike_ns, strikes = _sorted(raw.strike_ns, raw.strike_v, 5)   # state, applied torque
    torque_ns, torque_u = _sorted(raw.torque_ns, raw.torque_v, 1)
    impulse_ns, impulse_p = _sorted(raw.imp_ns, raw.imp_v, 1)
    summary = None
    if raw.summary_width:
        summary = np.frombuffer(raw.summaries, dtype=float).reshape(-1, raw.summary_width)
    w = RecordedWalk(bag=bag, params=params, other=other, start_ns=start_ns, starts=starts,
                     strike_ns=strike_ns, strikes=strikes[:, :4].copy(),
                     strike_u=strikes[:, 4].copy(), torque_ns=torque_ns,
                     torque_u=torque_u[:, 0], impulse_ns=impulse_ns, impulse_p=impulse_p[:, 0],
                     summary=summary, summary_labels=raw.summary_labels,
                     summary_skipped=raw.summary_skipped, final=raw.final,
                     final_values=raw.final_values, messages=raw.messages, counts=raw.counts)
    if samples:
        ns, v = _flat(raw.sample_ns, raw.sample_v, 5)         # (kind, state) per sample
        kind = v[:, 0].astype(int)
        order = np.lexsort((_KIND_RANK[kind], ns))     # stable: file order within a stamp/kind
        w.sample_ns, w.sample_kind, w.sample_states = ns[order], kind[order], v[order, 1:]
    _assemble(w)
    _outcome(w)
    return w
