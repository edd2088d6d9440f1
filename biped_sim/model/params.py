"""The one parameter table of the walker.

Every user-facing way of setting a parameter (the ``biped-walk`` CLI, the ROS 2
parameter descriptors of the nodes, the ``ros__parameters`` files in
``msg_configs/``) is generated from :class:`WalkerParams`: its fields carry a
description, a unit, a default (the paper's section 4) and an accepted range.

Symbols (Zhou, Jiang & Jiang 2023): ``hip_mass`` = m_H, ``foot_mass`` = m,
``leg_length`` = l, ``gravity`` = g, ``strike_angle`` = beta (inter-leg angle at
heel strike, in radians -- see the README on why the paper's "0.4 deg" is
0.4 rad), ``impulse_gain_a`` = a and ``impulse_offset_c`` = c of the impulse
law (6) ``p = a (theta_dot^-)^2 + c``.

In the paper's normalised time (``t / sqrt(l/g)``) neither ``gravity`` nor
``foot_mass`` enters the equations: ``gravity`` only sets the time scale used
at the ROS boundary (REP 103 SI units), ``foot_mass`` drops out because the
model assumes ``m / m_H -> 0`` (it is validated to be below ``hip_mass``).

Ranges are bounded on both sides so that every value inside them runs to a result in bounded
time or is refused with a reason (issue 10): a mass, length or acceleration of 1e-310 made
``sin(beta) / (l m_H)`` infinite (``theory --leg-length 1e-310`` never finished) or the time
scale ``sqrt(l/g)`` astronomically long (``run --gravity 1e-300``: endless samples). The lower
ends are 1e-3 of the SI unit (1 mm, 1 g, 1e-3 m/s^2, 1 mrad for beta; the foot 1 mg) and keep
every product at the ROS boundary (``m g l`` for the torque) a normal float; ``beta = 1e-9``
divided by ~0 in the theory (sin(beta) / (l m_H) in (13)). ``integrator_step`` stops at 1e-4:
DOP853's truncation error at 1e-3 is already below round-off (a nonlinear swing from the
paper's start state: strike time 3.68427021494197 at 1e-3 and at 0.05, and 3.5e-12 off at 1e-4,
round-off only), while 1e-4 costs 0.04 s per swing and 0.7 s for the longest one
(``integrator.DEFAULT_T_MAX``). ``real_time_factor`` is 0 (as fast as possible) or at least
1e-3 (1e-300 never published its first swing). The sample rates are bounded together with the
time scale by :func:`check_sampling`.
"""
from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass, field
from typing import Any, Iterator, Mapping

PLANTS = ("linear", "cubic", "nonlinear")
TORQUE_LAWS = ("paper", "measured", "exact", "passive")
#: the seed paper's three laws (``passive`` is the simplest-walker family's, issue 12)
PAPER_TORQUE_LAWS = TORQUE_LAWS[:3]
#: heel-strike guards: ``fixed`` (the paper: 2 theta + beta = 0) or ``foot-contact`` (Garcia et
#: al. 1998: the swing foot meets the ground, theta + gamma = 0 with theta < 0)
GUARDS = ("fixed", "foot-contact")
#: the walker of the seed paper: a fixed guard on level ground; its impulse law (6) is only
#: stated for a > 0, c < 0, and its closed forms (13)-(24) need them
PAPER_GUARD = "fixed"
#: the bound on every noise standard deviation (beyond it a walk falls at once and only costs
#: time), on the terrain's slope deviation (the slope's own range) and on the seed (int64)
MAX_SIGMA, MAX_TERRAIN, MAX_SEED = 10.0, 0.5, 2 ** 63 - 1
#: the noise fields of WalkerParams (:mod:`biped_sim.model.noise`), the sensor's in state order
SENSOR_NOISE_FIELDS = ("noise_sensor_theta", "noise_sensor_theta_dot", "noise_sensor_gamma",
                       "noise_sensor_gamma_dot")
NOISE_FIELDS = ("noise_impulse", "noise_torque") + SENSOR_NOISE_FIELDS + (
    "noise_terrain", "noise_push", "noise_seed")


def _param(default: Any, description: str, unit: str, low: float | None = None,
           high: float | None = None, *, low_open: bool = False, high_open: bool = False,
           choices: tuple[str, ...] | None = None, flag: str | None = None,
           integer: bool = False, zero_ok: bool = False) -> Any:
    """A dataclass field carrying the table's metadata (Drake's named_vector style);
    ``zero_ok``: 0 is accepted besides the range (an "off" value below ``low``)."""
    return field(default=default, metadata=dict(
        description=description, unit=unit, low=low, high=high, low_open=low_open,
        high_open=high_open, choices=choices, flag=flag, integer=integer, zero_ok=zero_ok))


class _Table:
    """What both parameter tables share: validation from the field metadata, copies, mappings."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            check_value(f.name, getattr(self, f.name))

    def replace(self, **changes: Any):
        """A copy with ``changes`` applied (validated again)."""
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]):
        """Build from a mapping, refusing unknown keys with a clear message."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown parameter(s) {', '.join(unknown)}; accepted: "
                             f"{', '.join(sorted(known))}")
        return cls(**{k: coerce(k, v) for k, v in values.items()})


@dataclass(frozen=True)
class WalkerParams(_Table):
    """Parameters of the semi-passive walker, validated at construction.

    Raises
    ------
    ValueError
        Naming the field, the value and the accepted range, for any value
        outside its range (non-finite values included).
    """

    hip_mass: float = _param(10.0, "hip point mass m_H", "kg", 1.0e-3, 1.0e4)
    foot_mass: float = _param(1.0, "foot mass m (drops out of the motion: the model takes m/m_H -> 0; "
                              "it scales the hip torque at the ROS boundary, N m = u m g l)", "kg",
                              1.0e-6, 1.0e4)
    leg_length: float = _param(1.0, "leg length l", "m", 1.0e-3, 100.0)
    gravity: float = _param(9.8, "gravitational acceleration g (sets the time scale sqrt(l/g))",
                            "m/s^2", 1.0e-3, 100.0)
    strike_angle: float = _param(0.4, "inter-leg angle beta at heel strike (guard 2 theta + beta = 0)",
                                 "rad", 1.0e-3, 1.2, flag="beta")
    impulse_gain_a: float = _param(117.0, "gain a of the impulse law (6) p = a theta_dot^2 + c (a > 0 "
                                   "on the paper's walker: guard fixed, slope 0; a >= 0 otherwise)",
                                   "p per (rad/t_n)^2", 0.0, 1.0e5, flag="a")
    impulse_offset_c: float = _param(-5.5, "offset c of the impulse law (6) (c < 0 on the paper's "
                                     "walker; any c otherwise: 0 is no push-off, a = 0 a constant "
                                     "push-off, Kuo's P)",
                                     "p (normalised impulse p = P sqrt(l/g), P in N s)", -1.0e5, 1.0e5,
                                     flag="c")
    plant: str = _param("linear", "swing-phase plant: linear (7), cubic (25) or nonlinear (1)",
                        "", choices=PLANTS)
    torque_law: str = _param("paper", "hip torque law: paper (11)-(12), measured (12 redone for the "
                             "measured start state), exact (root finding on the plant) or passive "
                             "(u = 0, Garcia 1998)", "",
                             choices=TORQUE_LAWS, flag="law")
    x0: float = _param(-0.21, "stance-leg angular velocity theta_dot at the start of step 0 "
                       "(start state (beta/2, x0, -beta/2, cos(beta) x0))", "rad/t_n", -5.0, 5.0)
    slope: float = _param(0.0, "ground slope alpha, downhill along the walk (0: level ground, the "
                          "paper; gravity along the slope in (1), Garcia et al. 1998; nonlinear "
                          "plant only)", "rad", -0.5, 0.5)
    guard: str = _param("fixed", "heel-strike guard: fixed (the paper: 2 theta + beta = 0) or "
                        "foot-contact (Garcia 1998: the swing foot meets the ground, theta + gamma "
                        "= 0 with theta < 0; the inter-leg angle at strike is then a result)", "",
                        choices=GUARDS)
    # -- noise (issue 13, biped_sim/model/noise.py): 0 is off; the simulator applies the
    # impulse, torque, terrain and push noise, the controller sees the sensor noise
    noise_impulse: float = _param(0.0, "std. dev. sigma_p of the push-off impulse the plant "
                                  "applies, p + sigma_p xi_k (the controller commands p)",
                                  "p", 0.0, MAX_SIGMA)
    noise_torque: float = _param(0.0, "std. dev. of the hip torque the plant applies, u + sigma_u "
                                 "xi_k, for the whole step", "u (u m g l in N m)", 0.0, MAX_SIGMA)
    noise_sensor_theta: float = _param(0.0, "std. dev. of the sensor noise on theta0 the torque "
                                       "law sees", "rad", 0.0, MAX_SIGMA)
    noise_sensor_theta_dot: float = _param(0.0, "std. dev. of the sensor noise on theta_dot0 the "
                                           "torque law sees", "rad/t_n", 0.0, MAX_SIGMA)
    noise_sensor_gamma: float = _param(0.0, "std. dev. of the sensor noise on gamma0 the torque "
                                       "law sees", "rad", 0.0, MAX_SIGMA)
    noise_sensor_gamma_dot: float = _param(0.0, "std. dev. of the sensor noise on gamma_dot0 the "
                                           "torque law sees", "rad/t_n", 0.0, MAX_SIGMA)
    noise_terrain: float = _param(0.0, "rough terrain: std. dev. of each step's ground slope "
                                  "about slope (the line from the stance foot to the next "
                                  "foothold; Byl & Tedrake 2009; not bounded per step); "
                                  "nonlinear plant only", "rad",
                                  0.0, MAX_TERRAIN, flag="terrain")
    noise_push: float = _param(0.0, "random pushes: std. dev. of a horizontal push on the hip "
                               "once per step, at a uniformly random time of the step, as its "
                               "impulse over m_H (the velocity it would give a free hip; the "
                               "stance foot holds, so the hip keeps the part along its path)",
                               "sqrt(g l) (m/s over sqrt(g l))", 0.0, MAX_SIGMA)
    noise_seed: int = _param(0, "seed of the noise (counter-based draws: the same seed gives the "
                             "same noise on every run, worker and order)", "", 0, MAX_SEED,
                             integer=True, flag="seed")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.foot_mass >= self.hip_mass:
            raise ValueError(f"foot_mass={self.foot_mass!r} is not accepted: the model needs "
                             f"foot_mass < hip_mass={self.hip_mass!r} (m/m_H << 1)")
        if self.noise_terrain != 0.0 and self.plant != "nonlinear":
            raise ValueError(f"noise_terrain={self.noise_terrain!r} is not accepted with "
                             f"plant={self.plant}: rough terrain is a slope per step, and the "
                             "linear (7) and cubic (25) plants are level-ground expansions; it "
                             "needs plant=nonlinear (or noise_terrain=0)")
        if self.slope != 0.0 and self.plant != "nonlinear":
            raise ValueError(f"slope={self.slope!r} is not accepted with plant={self.plant}: the "
                             "linear (7) and cubic (25) plants are the paper's level-ground "
                             "expansions; a slope needs plant=nonlinear (or slope=0)")
        if self.paper_walker:
            for name, ok, need in (("impulse_gain_a", self.impulse_gain_a > 0.0, "a > 0"),
                                   ("impulse_offset_c", self.impulse_offset_c < 0.0, "c < 0")):
                if not ok:
                    raise ValueError(
                        f"{name}={getattr(self, name)!r} is not accepted: the paper's walker "
                        f"(guard fixed, slope 0) needs {need} in (6); the range is "
                        f"{range_text(name)} with guard foot-contact or a slope")

    @property
    def paper_walker(self) -> bool:
        """The seed paper's walker: the fixed guard on level ground (its (6) needs a > 0, c < 0)."""
        return self.guard == PAPER_GUARD and self.slope == 0.0

    def noise_on(self) -> dict[str, Any]:
        """The noise fields that are on, with the seed ({} without noise)."""
        on = {n: getattr(self, n) for n in NOISE_FIELDS if n != "noise_seed" and getattr(self, n)}
        return dict(on, noise_seed=self.noise_seed) if on else {}

    @property
    def noisy(self) -> bool:
        """Any noise source is on."""
        return any(getattr(self, n) for n in NOISE_FIELDS if n != "noise_seed")

    @property
    def impulse_scale(self) -> float:
        """``sin(beta) / (l m_H)``: the factor of p in the impact map (3) and the map (13)."""
        return math.sin(self.strike_angle) / (self.leg_length * self.hip_mass)

    @property
    def time_scale(self) -> float:
        """``sqrt(l/g)`` in seconds: one unit of the paper's normalised time."""
        return math.sqrt(self.leg_length / self.gravity)


@dataclass(frozen=True)
class RunSettings(_Table):
    """How a ROS run is carried out (the simulator node's own parameters; not the physics).

    Same table machinery as :class:`WalkerParams`: every field has a description, unit,
    default and range, feeding the ``biped-walk run`` flags, the simulator node's parameter
    descriptors and the params files.
    """

    steps: int = _param(100, "steps to walk before the run ends", "steps", 0, 10_000_000,
                        integer=True)
    publish_rate: float = _param(50.0, "joint_states (and /clock) sample rate on the global "
                                 "sim-time grid t = j / rate", "Hz", 0.0, 10_000.0, low_open=True)
    marker_rate: float = _param(10.0, "walker_markers rate in sim time (0: step starts only)",
                                "Hz", 0.0, 1000.0)
    command_timeout: float = _param(10.0, "wall-clock wait for a controller command before the "
                                    "simulator gives up", "s", 0.0, 3600.0, low_open=True)
    startup_timeout: float = _param(30.0, "wall-clock wait for the controller (and the recorder) "
                                    "to be discovered", "s", 0.0, 3600.0, low_open=True)
    real_time_factor: float = _param(0.0, "sim seconds per wall second for publishing the "
                                     "samples (0: as fast as possible, lockstep only)", "",
                                     1.0e-3, 1.0e6, flag="real-time", zero_ok=True)
    integrator_step: float = _param(0.05, "DOP853 fixed step of the cubic/nonlinear plants "
                                    "(the strike is located exactly regardless)", "t_n",
                                    1.0e-4, 0.5)
    relay_rate: int = _param(500, "most messages per second (wall clock) of each sample stream "
                             "(joint_states, /clock, walker_markers) the public relay sends "
                             "foreign readers; above it a stream is thinned evenly and counted "
                             "(relay_limited); step starts and the per-step topics always pass. "
                             "The walk's own nodes and the bag get every message (0: no limit)",
                             "1/s", 1, 1_000_000_000, integer=True, zero_ok=True)


def spec(name: str) -> dict[str, Any]:
    """The metadata (description, unit, default, range, choices) of one field of either table."""
    for table in (WalkerParams, RunSettings):
        for f in dataclasses.fields(table):
            if f.name == name:
                return dict(f.metadata, name=name, default=f.default)
    raise KeyError(name)


def specs(table: type = None) -> Iterator[dict[str, Any]]:
    """The metadata of every field of ``table`` (default :class:`WalkerParams`), in order."""
    for f in dataclasses.fields(table or WalkerParams):
        yield spec(f.name)


def range_text(name: str) -> str:
    """Human-readable accepted range of a field, e.g. ``(0, 10000]``."""
    s = spec(name)
    if s["choices"]:
        return "one of " + ", ".join(s["choices"])
    lo = "(" if s["low_open"] else "["
    hi = ")" if s["high_open"] else "]"
    fmt = "d" if s["integer"] else "g"
    return f"{'0 or ' if s['zero_ok'] else ''}{lo}{s['low']:{fmt}}, {s['high']:{fmt}}{hi}"


def coerce(name: str, value: Any) -> Any:
    """Convert a user-supplied value (string, int, ...) to the field's type or raise ValueError."""
    s = spec(name)
    if s["choices"]:
        return str(value)
    if isinstance(value, bool):
        raise ValueError(f"{name}={value!r} is not accepted: a number in {range_text(name)} is needed")
    if s["integer"]:
        if isinstance(value, int):
            return value
        try:
            return int(str(value).strip())          # exact: a seed has 19 digits
        except (TypeError, ValueError):
            pass
        try:
            f = float(value)
            if f == int(f):
                return int(f)
        except (TypeError, ValueError, OverflowError):
            pass
        raise ValueError(f"{name}={value!r} is not accepted: a whole number in {range_text(name)} "
                         "is needed")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} is not accepted: a number in {range_text(name)} "
                         "is needed") from None


def check_value(name: str, value: Any) -> None:
    """Raise ValueError naming ``name``, ``value`` and the accepted range if ``value`` is out of it."""
    s = spec(name)
    if s["choices"]:
        if value not in s["choices"]:
            raise ValueError(f"{name}={value!r} is not accepted: {range_text(name)}")
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name}={value!r} is not accepted: a number in {range_text(name)} is needed")
    if s["integer"] and not (isinstance(value, int) or float(value).is_integer()):
        raise ValueError(f"{name}={value!r} is not accepted: a whole number in {range_text(name)} "
                         "is needed")
    if s["integer"] and isinstance(value, int):
        if not (s["low"] <= value <= s["high"] or (s["zero_ok"] and value == 0)):
            # exactly: float() rounds 2**63 - 1
            raise ValueError(f"{name}={value!r} is not accepted: the range is {range_text(name)} "
                             f"{s['unit']}".rstrip())
        return
    v = float(value)
    if v != 0.0 and abs(v) < sys.float_info.min:
        # a subnormal float has lost precision; theory --c=-2.2e-311 failed in a root finder
        # (the fuzz tier's random sweep found it)
        raise ValueError(f"{name}={value!r} is not accepted: a subnormal number (|value| < "
                         f"{sys.float_info.min:g}); the range is {range_text(name)} {s['unit']}".rstrip())
    lo, hi = s["low"], s["high"]
    ok = math.isfinite(v)
    if ok and s["zero_ok"] and v == 0.0:
        return
    if ok and lo is not None:
        ok = v > lo if s["low_open"] else v >= lo
    if ok and hi is not None:
        ok = v < hi if s["high_open"] else v <= hi
    if not ok:
        raise ValueError(f"{name}={value!r} is not accepted: the range is {range_text(name)} "
                         f"{s['unit']}".rstrip())


#: the most joint_states (or marker) samples per unit of normalised time (``sqrt(l/g)`` s):
#: about 4 t_n per step at the paper's gait, so at most ~80,000 samples per step (a few seconds
#: of lockstep publishing); the 10 kHz test walks 3,130 per t_n
MAX_SAMPLES_PER_TN = 20_000.0


def check_sampling(params: WalkerParams, settings: RunSettings) -> None:
    """Raise ValueError when a rate times the time scale ``sqrt(l/g)`` exceeds
    :data:`MAX_SAMPLES_PER_TN` (each field is in range, their product is not bounded:
    ``run --gravity 1e-3 --publish-rate 4000`` asks for 126,000 samples per t_n)."""
    for name in ("publish_rate", "marker_rate"):
        rate = getattr(settings, name)
        per_tn = rate * params.time_scale
        if per_tn > MAX_SAMPLES_PER_TN:
            raise ValueError(
                f"{name}={rate:g} Hz is not accepted with leg_length={params.leg_length:g} m and "
                f"gravity={params.gravity:g} m/s^2: {per_tn:.4g} samples per unit of normalised "
                f"time sqrt(l/g)={params.time_scale:.4g} s; accepted: at most "
                f"{MAX_SAMPLES_PER_TN:g} ({name} <= {MAX_SAMPLES_PER_TN / params.time_scale:.4g} Hz)")
