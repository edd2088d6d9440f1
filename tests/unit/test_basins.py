"""Issue 13, basins of attraction: the stride map's interval (13) and the full walker's grids.

Sources of the expected values: the paper's section 4 (x01 = -0.2083, a1 = 119.7092, through
:mod:`biped_sim.theory.paper`); the quadratic formula for the interval's lower end, solved here
independently of the brentq root (``f1(x) = -x_crit`` is
``a S x^2 + cos(beta) x + c S + x_crit = 0``);
the midstance boundary (16) ``x_crit = beta/2`` of the linear plant; the paper's law's multiplier
-17.17 (README item 4: it falls at step 13 from x0 = -0.21).
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from biped_controller.laws import exact_torque, impulse, paper_torque
from biped_sim.app.basins import basins
from biped_sim.model.hybrid import walk
from biped_sim.model.params import WalkerParams
from biped_sim.theory import basins as bt
from biped_sim.theory.closed_form import a1, fixed_points, stride_map
from biped_sim.theory.floquet import find_fixed_point
from biped_sim.theory.paper import by_quantity

P = WalkerParams(torque_law="exact")               # the paper's section 4, exact law, linear
BETA = P.strike_angle
B = bt.stride_map_basin(P)


def _quadratic_lower_end(params: WalkerParams, xc: float) -> float:
    a, c, S, cb = (params.impulse_gain_a, params.impulse_offset_c, params.impulse_scale,
                   math.cos(params.strike_angle))
    return (-cb - math.sqrt(cb * cb - 4.0 * a * S * (c * S + xc))) / (2.0 * a * S)


def test_interval_ends_satisfy_their_defining_equations():
    assert B.attractor == "period-1" and B.invariant and not B.empty
    assert B.x_crit == BETA / 2 and B.hi == -BETA / 2                  # (16) on the linear plant
    assert abs(stride_map(B.lo, P) + B.x_crit) < 1e-10                 # f1(x_L) = -x_crit
    assert B.lo == pytest.approx(_quadratic_lower_end(P, B.x_crit), abs=1e-12)
    assert B.lo == pytest.approx(-0.2165291860, abs=1e-10)
    x01, x02 = fixed_points(P)
    assert B.free_hi == x02 and abs(stride_map(B.free_lo, P) - x02) < 1e-10
    assert B.free_lo < B.lo < x01 < B.hi < x02
    printed = by_quantity()["x01"]
    assert abs(x01 - printed.printed) <= printed.tolerance and B.lo < printed.printed < B.hi
    # the capture radius of the module docstring, and TOL a fifth of it
    a_s = P.impulse_gain_a * P.impulse_scale
    assert B.capture_radius == pytest.approx((1 + B.multiplier) / a_s)
    assert B.capture_radius == pytest.approx(0.0049877, abs=1e-7) and bt.TOL < B.capture_radius / 4


def _orbit(x: float, n: int) -> tuple[int, float]:
    """(steps walked, up to n, and the next start) of (13) from x: a step from x >= -x_crit
    cannot be walked (16)."""
    for k in range(n):
        if not x < -B.x_crit:
            return k, x
        x = stride_map(x, P)
    return n, x


@pytest.mark.parametrize("eps", [1e-6, 1e-9])
def test_just_inside_converges_and_just_outside_falls(eps):
    for x in (B.lo + eps, B.hi - eps):
        walked, last = _orbit(x, 3000)
        assert walked == 3000 and abs(last - B.x01) < 1e-12, (x, last)
    assert _orbit(B.lo - eps, 10)[0] == 1                      # lands above -x_crit: falls at 1
    assert _orbit(B.hi, 10)[0] == 0 and _orbit(B.hi + eps, 10)[0] == 0   # falls at step 0


def test_the_hybrid_walker_falls_just_outside_and_converges_just_inside():
    for x0, fall_step in ((B.lo - 1e-4, 1), (B.hi + 1e-4, 0)):
        r = walk(P, exact_torque, impulse, 50, x0=x0)
        assert r.fell and r.fall_step == fall_step, (x0, r.fall_reason)
    for x0 in (B.lo + 1e-4, B.hi - 1e-4):
        r = walk(P, exact_torque, impulse, 400, x0=x0)
        assert not r.fell and abs(r.x[-1] - B.x01) < 1e-6, (x0, r.x[-1])


def test_dense_grid_iteration_agrees_with_the_exact_ends():
    g = bt.stride_map_grid(P, B)
    assert g["agrees"] and g["runs"] == 1, g
    assert abs(g["converged_lo"] - B.lo) <= g["spacing"]
    assert abs(g["converged_hi"] - B.hi) <= g["spacing"]
    assert g["fraction"] == pytest.approx(1 / 3, abs=2e-3)        # the window is 3 widths


def test_past_the_flip_the_period2_orbit_holds_the_basin_and_at_a120_none_walks():
    q = P.replace(impulse_gain_a=119.75)                           # a1 = 119.7092 < 119.75
    assert a1(q) == pytest.approx(by_quantity()["a1"].printed, abs=5e-5)
    b = bt.stride_map_basin(q)
    assert b.attractor == "period-2" and len(b.attractor_points) == 2 and abs(b.multiplier) < 1
    assert abs(stride_map(b.lo, q) + b.x_crit) < 1e-10 and b.hi == -b.x_crit
    assert bt.stride_map_grid(q, b)["agrees"]
    # the paper's a = 120: the period-2 orbit's upper point is above -x_crit (README item 3)
    b120 = bt.stride_map_basin(q.replace(impulse_gain_a=120.0))
    assert b120.empty and b120.attractor == "none"
    assert bt.stride_map_grid(q.replace(impulse_gain_a=120.0), b120)["fraction"] == 0.0


def test_default_steps_from_the_multiplier():
    rho = abs(B.multiplier)
    n = bt.default_steps(rho, 0.02, 1e-3)
    assert n == 2 * math.ceil(math.log(0.05) / math.log(rho)) == 262
    assert rho ** (n / 2) * 0.02 <= 1e-3 < rho ** (n / 2 - 1) * 0.02
    assert bt.default_steps(17.17, 0.02) == bt.UNSTABLE_STEPS


@pytest.fixture(scope="module")
def fixed_point():
    fp = find_fixed_point(P, exact_torque, impulse)
    assert fp.converged and fp.stable
    return fp


def test_full_walker_on_the_line_agrees_with_the_stride_map_interval(fixed_point):
    """The paper's start states (beta/2, x0, -beta/2, cos(beta) x0) under the exact law on the
    linear plant: the converged x0 are (13)'s interval, to the grid spacing."""
    x0s = np.linspace(B.lo - 0.5 * (B.hi - B.lo), B.hi + 0.5 * (B.hi - B.lo), 40)
    spacing = x0s[1] - x0s[0]
    assert np.min(np.abs(x0s[:, None] - [B.lo, B.hi])) > 0.1 * spacing    # no start on an end
    labels, _ = bt.walk_cells(P, exact_torque, impulse, bt.line_starts(P, x0s),
                              fixed_point.fixed_point, 400)
    conv = x0s[labels == bt.CONVERGED]
    assert abs(conv.min() - B.lo) <= spacing and abs(conv.max() - B.hi) <= spacing
    inside = (x0s > B.lo) & (x0s < B.hi)
    assert np.array_equal(labels == bt.CONVERGED, inside)
    assert np.all(labels[~inside] == bt.FELL)


def test_exact_law_planes_follow_the_stride_map(fixed_point):
    """Rates: the exact law places the swing leg whatever gamma_dot0, so the basin is the band
    theta_dot0 in (13)'s interval. Offsets: a start converges iff its energy-equivalent x0
    (theory.energy_x0) is in the interval. Each cell is one start: only a start within 1e-9 of
    an end (the walker's rounding) is not judged."""
    fp = fixed_point.fixed_point
    for plane in ("rates", "offsets"):
        xs, ys, starts = bt.plane_starts(P, fp, plane, 11)
        labels, _ = bt.walk_cells(P, exact_torque, impulse, starts.reshape(-1, 4), fp, 300)
        labels = labels.reshape(starts.shape[:2])
        x_eq = bt.energy_x0(P, starts[..., 0], starts[..., 1])
        clear = (np.minimum(np.abs(x_eq - B.lo), np.abs(x_eq - B.hi)) > 1e-9) | np.isnan(x_eq)
        expected = (x_eq > B.lo) & (x_eq < B.hi)
        assert clear.all() and expected.any() and (~expected).any(), plane
        assert np.array_equal(labels == bt.CONVERGED, expected), plane
        assert not (labels == bt.OTHER).any()


def test_paper_law_has_no_basin():
    """(11)-(12): its fixed point is unstable (-17.17, README item 4), and every start falls."""
    q = P.replace(torque_law="paper")
    fp = find_fixed_point(q, paper_torque, impulse)
    assert fp.converged and max(abs(fp.multipliers)) == pytest.approx(17.1697, abs=1e-3)
    for plane in ("rates", "offsets"):
        _, _, starts = bt.plane_starts(q, fp.fixed_point, plane, 7)
        labels, when = bt.walk_cells(q, paper_torque, impulse, starts.reshape(-1, 4),
                                     fp.fixed_point, bt.UNSTABLE_STEPS, stable=False)
        assert np.all(labels == bt.FELL) and when.max() <= 25, (plane, when.max())


def test_app_summary_keys_and_the_line_check():
    out = basins(P, grid=9, planes=("rates",))
    assert set(out) >= {"parameters", "stride_map", "fixed_point", "planes", "line", "seconds"}
    assert out["stride_map"]["lo"] == B.lo and out["line"]["agrees"] is True
    r = out["planes"]["rates"]
    assert sum(r["fractions"].values()) == pytest.approx(1.0)
    assert np.array(r["labels"]).shape == (9, 9) and r["steps"] == 262
    assert r["extent"]["gamma_dot0"] == [r["y"][0], r["y"][-1]]      # the band spans gamma_dot0


def _cli(*args):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return subprocess.run([sys.executable, "-m", "biped_sim.app.cli", "basins", *args],
                          capture_output=True, text=True, timeout=120, env=env)


def test_cli_json_keys_and_values():
    p = _cli("--grid", "5", "--plane", "offsets", "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    s = d["stride_map"]
    assert s["lo"] == pytest.approx(B.lo, abs=1e-12) and s["hi"] == -0.2
    assert s["attractor"] == "period-1" and s["grid"]["agrees"] is True
    assert set(d["planes"]) == {"offsets"} and d["parameters"]["torque_law"] == "exact"
    assert set(d["planes"]["offsets"]["fractions"]) == {"converged", "fell", "other"}
    assert d["fixed_point"]["stable"] is True and d["line"]["agrees"] is True


@pytest.mark.parametrize("args", [("--grid", "2"), ("--span-offset", "0.4"), ("--plane", "up"),
                                  ("--tol", "nan"), ("--out", "/tmp/basins.txt")])
def test_cli_bad_input_is_one_line_and_exit_2(args):
    p = _cli(*args)
    assert p.returncode == 2 and p.stdout == "", (args, p.stdout, p.stderr)
    assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr, p.stderr
    assert "error:" in p.stderr
