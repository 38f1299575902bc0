"""The pure curve helpers, checked against numpy."""

from __future__ import annotations

import numpy as np

from prehend_dash.analysis import decimate, metrics, moving_average, outcome_counts, series_of


def test_moving_average_matches_numpy():
    rng = np.random.default_rng(1)
    x = np.arange(200, dtype=float)
    y = rng.normal(size=200)
    for w in (1, 3, 10, 50):
        xs, ys = moving_average(list(zip(x[::-1], y[::-1])), w)  # order of input is irrelevant
        ref = [y[max(0, i - w + 1) : i + 1].mean() for i in range(200)]
        assert xs == list(x)
        np.testing.assert_allclose(ys, ref, rtol=1e-12, atol=1e-12)


def test_decimate_keeps_the_ends_and_the_limit():
    xs, ys = decimate(list(range(10_000)), list(range(10_000)), 500)
    assert len(xs) <= 501 and xs[0] == 0 and xs[-1] == 9_999 and xs == sorted(xs)
    assert decimate([1, 2], [3, 4], 10) == ([1, 2], [3, 4])


def test_metrics_put_score_first_and_series_overall_first():
    curves = {"settle_time_s/box": [], "score/cup": [], "score": [], "score/box": []}
    assert metrics(curves) == ["score", "settle_time_s"]
    assert series_of(curves, "score") == ["score", "score/box", "score/cup"]


def test_outcome_counts_use_the_served_category():
    items = [
        {"state": "done", "category": "box settled"},
        {"state": "done", "category": "box moving"},
        {"state": "done", "category": "box settled"},
        {"state": "done"},  # a coordinator that names no category
        {"state": "failed", "category": None},
        {"state": "pending"},
    ]
    assert outcome_counts(items) == {"box moving": 1, "box settled": 2, "done": 1, "failed": 1, "pending": 1}


def test_outcome_categories_of_multi_phase_kinds_carry_the_phase():
    items = [
        {"phase": "learning", "state": "done", "category": "score ≥ 0.7"},
        {"phase": "learning", "state": "done", "category": "score < 0.7"},
        {"phase": "test", "state": "done", "category": "timed out"},
        {"phase": "models", "state": "failed"},
        {"phase": "trials", "state": "done", "category": "null"},
    ]
    assert outcome_counts(items) == {
        "learning: score < 0.7": 1, "learning: score ≥ 0.7": 1, "models: failed": 1, "null": 1,
        "test: timed out": 1,
    }
