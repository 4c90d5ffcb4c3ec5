"""ilad_bench.stats against values computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ilad_bench import stats


def test_mean_std_population_and_missing() -> None:
    m, s, n = stats.mean_std([0.2, 0.4, 0.6])
    assert m == pytest.approx(0.4)
    # population std: sqrt(((0.2)^2 + 0 + (0.2)^2) / 3)
    assert s == pytest.approx(math.sqrt(0.08 / 3))
    assert n == 3
    m, s, n = stats.mean_std([])
    assert math.isnan(m) and math.isnan(s) and n == 0


def test_iqm_is_mean_of_middle_half() -> None:
    # 1..8: drop 1, 2 and 7, 8 -> mean(3, 4, 5, 6) = 4.5
    assert stats.iqm(np.arange(1, 9, dtype=float)) == pytest.approx(4.5)
    # a matrix is flattened: 4 runs x 2 tasks of {0, 0, 0, 0, 1, 1, 10, 10} -> mean(0, 0, 1, 1)
    mat = np.array([[0, 1], [0, 1], [0, 10], [0, 10]], dtype=float)
    assert stats.iqm(mat) == pytest.approx(0.5)


def test_iqm_ci_brackets_estimate_and_is_reproducible() -> None:
    rng = np.random.default_rng(3)
    scores = rng.uniform(0, 1, size=(5, 3))
    est, lo, hi = stats.iqm_ci(scores, reps=500, seed=1)
    assert est == pytest.approx(stats.iqm(scores))
    assert lo <= est <= hi and lo < hi
    assert stats.iqm_ci(scores, reps=500, seed=1) == (est, lo, hi)
    # constant scores: every resample has the same IQM
    est, lo, hi = stats.iqm_ci(np.full((5, 2), 0.7), reps=200)
    assert (est, lo, hi) == pytest.approx((0.7, 0.7, 0.7))


def test_probability_of_improvement_hand_computed() -> None:
    # task 0: x = {1, 3}, y = {2, 2}: pairs (1>2 no, 1>2 no, 3>2, 3>2) -> 2/4 = 0.5
    # task 1: x = {5, 5}, y = {5, 4}: (5=5 half, 5>4, 5=5 half, 5>4) -> (0.5+1+0.5+1)/4 = 0.75
    x = np.array([[1, 5], [3, 5]], dtype=float)
    y = np.array([[2, 5], [2, 4]], dtype=float)
    assert stats.probability_of_improvement(x, y) == pytest.approx((0.5 + 0.75) / 2)
    assert stats.probability_of_improvement(y, x) == pytest.approx(1 - (0.5 + 0.75) / 2)
    assert stats.probability_of_improvement(x, x) == pytest.approx(0.5)
    p, lo, hi = stats.probability_of_improvement_ci(x, y, reps=200)
    assert lo <= p <= hi
    with pytest.raises(ValueError):
        stats.probability_of_improvement(x, y[:, :1])


def test_score_matrix_requires_every_task_and_trims_runs() -> None:
    cells = {"bottle": [0.1, 0.2, 0.3], "mug": [0.5, 0.6]}
    mat = stats.score_matrix(cells, ["bottle", "mug"])
    assert mat is not None and mat.shape == (2, 2)
    assert mat[:, 0].tolist() == [0.1, 0.2]
    assert stats.score_matrix(cells, ["bottle", "can"]) is None


def test_stratified_bootstrap_resamples_within_each_task() -> None:
    # task 0 runs {0, 1}: a resampled mean is 0, 0.5 or 1 with probability 1/4, 1/2, 1/4, so the
    # 95% percentile interval is [0, 1]; task 1 is constant and never mixes with task 0
    mat = np.array([[0.0, 5.0], [1.0, 5.0]])
    lo, hi = stats.stratified_bootstrap_ci(lambda m: float(m[:, 0].mean()), mat, reps=2000)
    assert (lo, hi) == (0.0, 1.0)
    lo, hi = stats.stratified_bootstrap_ci(lambda m: float(m[:, 1].mean()), mat, reps=200)
    assert (lo, hi) == (5.0, 5.0)
    # 50% interval of the same: the middle mass is all at 0.5
    lo, hi = stats.stratified_bootstrap_ci(lambda m: float(m[:, 0].mean()), mat, reps=2000, confidence=0.4)
    assert (lo, hi) == (0.5, 0.5)
