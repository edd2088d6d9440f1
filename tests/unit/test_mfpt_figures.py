"""The data behind the MFPT figures of issue 13 (biped_sim/app/mfpt_figures.py).

- The MFPT decreases in sigma_p at fixed a (more noise, earlier falls: an invariant).
- At a = 117 the Markov chain lies inside the Monte Carlo 95 % interval at every Monte Carlo
  point (the issue's cross-check, six sigma_p here instead of two).
- ``1/(1 - lambda_2)`` of the chain is its quasi-stationary escape time (Byl & Tedrake 2009):
  the MFPT from x01 exceeds it by a start transient of a few relaxation times
  ``1/(1 - |lambda01|)`` ((18)), so the two agree within a few percent where MFPT >> 1.
- Along c = -5.5 at the map's sigma_p the MFPT is largest at the a with the smallest
  |lambda01| (which is also the a farthest from midstance); below the deadbeat gain
  (lambda01 = 0) that stops: the margin, not the multiplier alone, sets the MFPT.
- The map marks exactly the (a, c) without a stable walkable fixed point of
  :func:`biped_sim.theory.closed_form.theory` ((14), (16), (18)).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from biped_sim.app import mfpt_figures as mfig
from biped_sim.theory.closed_form import theory


@pytest.fixture(scope="module")
def curves():
    return mfig.sigma_curves()


@pytest.fixture(scope="module")
def mc():
    return mfig.monte_carlo_points()


def test_mfpt_decreases_in_sigma(curves):
    for r in curves["rows"]:
        ok = np.isfinite(r["mfpt"])
        assert ok.any() and np.all(ok[np.argmax(ok):]), (
            f"a = {r['a']:g}: unresolved (above 1e10) only at the small-sigma end: {r['mfpt']}")
        m = r["mfpt"][ok]
        assert np.all(np.diff(m) < 0), f"a = {r['a']:g}: MFPT not decreasing in sigma_p: {m}"
    paper = next(r for r in curves["rows"] if r["a"] == 117.0)
    m = paper["mfpt"][np.isfinite(paper["mfpt"])]
    assert m.max() > 1e6 and m.min() < 3.0, "a = 117 spans MFPTs from ~2 to beyond 1e6 steps"


def test_the_chain_inside_the_monte_carlo_interval_at_a117(curves, mc):
    paper = next(r for r in curves["rows"] if r["a"] == 117.0)
    for p in mc:
        i = int(np.flatnonzero(curves["sigmas"] == p["sigma"])[0])
        lo, hi = p["mfpt_ci"]
        assert p["falls"] == p["walks"] == mfig.MC_WALKS, p              # no walk censored
        assert lo <= paper["mfpt"][i] <= hi, (
            f"sigma_p = {p['sigma']}: chain {paper['mfpt'][i]:.5g} outside the Monte Carlo "
            f"interval [{lo:.5g}, {hi:.5g}]")


def test_lambda2_is_the_escape_time_up_to_a_start_transient(curves):
    for r in curves["rows"]:
        m, q = r["mfpt"], r["mfpt_lambda2"]
        relax = 1.0 / (1.0 - abs(r["lambda01"]))
        mid = np.isfinite(m) & (m <= 1e6)          # where the absolute difference is resolved
        d = m[mid] - q[mid]
        assert np.all(d > 0) and np.all(d <= 3.0 * relax), (
            f"a = {r['a']:g}: MFPT - 1/(1 - lambda2) = {d} not in (0, 3 x {relax:.1f}]")
        big = np.isfinite(m) & (m >= 1e3)
        rel = np.abs(q[big] / m[big] - 1.0)
        assert np.all(rel < 0.05), f"a = {r['a']:g}: relative differences {rel} (measured <= 3.9 %)"


def test_along_c_the_mfpt_is_largest_at_the_smallest_multiplier():
    row = mfig.mfpt_map(mfig.MAP_A, [-5.5])
    ok = row["status"][0] == mfig.STABLE
    a = row["a"][ok]
    m = row["mfpt"][0, ok]
    lam = np.array([abs(mfig.period1(mfig.params_at(v))["lambda01"]) for v in a])
    fin = np.isfinite(m)
    assert fin.sum() >= 10 and np.all(np.diff(m[fin]) < 0), m          # falls as a grows
    assert np.all(np.diff(lam) > 0)                                     # |lambda01| grows with a
    assert np.all(np.isinf(m[: np.argmax(fin)])), "the small-a end is above the ceiling"
    assert a[fin][np.argmax(m[fin])] == a[fin][np.argmin(lam[fin])]


def test_below_the_deadbeat_gain_the_mfpt_keeps_rising():
    """lambda01 = 0 at ``a0 = ((cos b - 1)^2 - 1) / (4 c S^2)`` (18): about 29.8 at c = -5.5.
    At a = 20 (lambda01 = +0.18) the fixed point is farther from midstance and walks longer."""
    p = mfig.params_at(117.0)
    S, cb, c = p.impulse_scale, math.cos(p.strike_angle), p.impulse_offset_c
    a0 = ((cb - 1.0) ** 2 - 1.0) / (4.0 * c * S * S)
    dead, below = mfig.period1(mfig.params_at(a0)), mfig.period1(mfig.params_at(20.0))
    assert abs(dead["lambda01"]) < 1e-12 and abs(below["lambda01"]) > 0.1
    assert below["margin"] > dead["margin"]
    m_dead = mfig.chain(mfig.params_at(a0), 2.0)["mfpt"]
    m_below = mfig.chain(mfig.params_at(20.0), 2.0)["mfpt"]
    assert m_below > 10.0 * m_dead, (m_below, m_dead)       # measured 2580 against 124


def test_the_map_marks_exactly_the_cells_without_a_stable_fixed_point():
    status = mfig.map_status(mfig.MAP_A, mfig.MAP_C)
    for i, c in enumerate(mfig.MAP_C):
        for j, a in enumerate(mfig.MAP_A):
            th = theory(mfig.params_at(a, c))
            want = (mfig.CANNOT_WALK if not th.period1_feasible
                    else mfig.STABLE if th.period1_stable else mfig.UNSTABLE)
            assert status[i, j] == want, (a, c, status[i, j], th.period1_stable,
                                          th.period1_feasible)
    assert {0, 1, 2} <= set(np.unique(status)), "the figure's grid shows all three cases"
    coarse = mfig.mfpt_map(mfig.MAP_A[::8], mfig.MAP_C[::8])
    assert np.array_equal(np.isnan(coarse["mfpt"]), coarse["status"] != mfig.STABLE)
    assert np.all(coarse["mfpt"][coarse["status"] == mfig.STABLE] >= 1.0)


def test_the_paper_star_and_the_survival_sigmas():
    """The map's star (300 cells) against the 4000-walk interval [101.48, 107.53] of the README;
    the README's sigma_p at which the MFPT falls to 1000 and 100 steps (``python -m
    biped_sim.app.mfpt_figures``, 2000 cells, printed to 4 digits: 3 %, the MFPT's slope
    d ln MFPT / d ln sigma_p being about -6.5 there); sigma_at inverts the chain."""
    m = mfig.mfpt_map(mfig.MAP_A[:1], mfig.MAP_C[:1])["paper"]
    assert 101.48 <= m <= 107.53, m
    p = mfig.params_at(117.0)
    for s, n in ((0.0174, 1000.0), (0.0304, 100.0)):
        assert abs(mfig.chain(p, s)["mfpt"] / n - 1.0) < 0.03, (s, n)
    s = mfig.sigma_at(p, 100.0, cells=300)
    assert abs(mfig.chain(p, s, 300)["mfpt"] / 100.0 - 1.0) < 1e-3, s
