"""``scripts/bench_attach.py``'s arithmetic: windows between the reader's toggles, each
attached window against the detached ones beside it, the A/A check, the block bootstrap
(hand-counted cases)."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))

import bench_attach  # noqa: E402

S = 1_000_000_000           # ns


def test_windows_count_the_steps_between_toggles_inside_the_walk_only():
    toggles = [("on", 0), ("off", 2 * S), ("on", 4 * S), ("off", 6 * S), ("on", 8 * S)]
    # steps every 0.1 s from 1 s to 7 s: the first window starts before the walk, the last
    # ends after it; [2, 4) holds 20 steps, [4, 6) 20 steps
    steps = [S + i * S // 10 for i in range(61)]
    assert bench_attach.windows(toggles, steps) == [("off", 10.0), ("on", 10.0)]
    # the first 0.5 s of each window left out: [2.5, 4) and [4.5, 6) hold 15 steps each
    assert bench_attach.windows(toggles, steps, 0.5) == [("off", 10.0), ("on", 10.0)]
    assert bench_attach.windows(toggles, steps[:30], 0.5) == []       # the walk ends at 3.9 s
    assert bench_attach.windows(toggles, []) == []


def test_an_attached_window_is_compared_with_the_detached_ones_beside_it():
    wins = [("off", 100.0), ("on", 90.0), ("off", 80.0), ("on", 40.0)]
    assert bench_attach.pair_ratios(wins) == pytest.approx([1.0, 0.5])
    assert bench_attach.pooled(wins) == pytest.approx(65.0 / 90.0)
    assert bench_attach.pooled([("on", 5.0)]) is None


def test_the_aa_check_compares_each_detached_window_with_the_detached_ones_beside_it():
    wins = [("off", 100.0), ("on", 1.0), ("off", 50.0), ("on", 1.0), ("off", 100.0)]
    assert bench_attach.pair_ratios(wins, "off") == pytest.approx([2.0, 0.5, 2.0])


def test_the_median_interval_holds_the_median_and_is_reproducible():
    walks = [[0.8, 0.9, 0.95, 1.0, 1.0], [1.05, 1.1, 1.2, 0.85, 0.97]]
    xs = sorted(x for w in walks for x in w)
    lo, hi = bench_attach.median_interval(walks)
    assert xs[0] <= lo <= xs[4] <= xs[5] <= hi <= xs[-1]
    assert bench_attach.median_interval(walks) == (lo, hi)
    assert bench_attach.median_interval([[1.0] * 5, [1.0]]) == (1.0, 1.0)
    med, text = bench_attach.verdict("x", walks)
    assert med == pytest.approx((xs[4] + xs[5]) / 2) and "median of 10" in text
    assert bench_attach.verdict("x", [[], []])[0] is None
