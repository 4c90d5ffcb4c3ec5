"""Small, pure statistics for the result tables (rliable-style, Agarwal et al. 2021).

Scores are success rates in [0, 1]. A score matrix has shape (num_runs, num_tasks): one row per
seed, one column per category. The paper reports mean +/- std over 5 seeds (Tab. 1); with so few
seeds we also report the interquartile mean (IQM) with a 95% stratified-bootstrap confidence
interval and the probability of improvement, computed with the `rliable` package.
"""

from __future__ import annotations

import math
from typing import Callable, Mapping, Sequence

import numpy as np


def mean_std(values: Sequence[float]) -> tuple[float, float, int]:
    """Mean, population standard deviation (ddof=0, as numpy and the paper's tables) and count.

    Returns (nan, nan, 0) for no values: a missing cell is never reported as zero.
    """
    arr = np.asarray(list(values), dtype=float)
    if arr.size == 0:
        return math.nan, math.nan, 0
    return float(arr.mean()), float(arr.std()), int(arr.size)


def iqm(scores: np.ndarray | Sequence[float]) -> float:
    """Interquartile mean: the mean of the middle 50% of all scores (25% trimmed each side)."""
    from rliable import metrics

    arr = np.asarray(scores, dtype=float)
    if arr.size == 0:
        return math.nan
    return float(metrics.aggregate_iqm(arr))


def stratified_bootstrap_ci(
    func: Callable[..., float],
    *matrices: np.ndarray,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile confidence interval of `func(*matrices)` under the stratified bootstrap.

    Each matrix is (num_runs, num_tasks); in every replicate the runs of each task (column) are
    resampled with replacement, independently per matrix and per task, as rliable's
    `StratifiedIndependentBootstrap` does. (rliable's own `library` module imports `arch`, which
    does not import with pandas 3, so the resampling is done here; the statistics are rliable's.)
    """
    rng = np.random.default_rng(seed)
    mats = [_matrix(m) for m in matrices]
    values = np.empty(reps)
    for r in range(reps):
        resampled = []
        for m in mats:
            n, k = m.shape
            idx = rng.integers(0, n, size=(n, k))
            resampled.append(np.take_along_axis(m, idx, axis=0))
        values[r] = func(*resampled)
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(values, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def iqm_ci(
    scores: np.ndarray, *, reps: int = 2000, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """IQM of a (num_runs, num_tasks) matrix with its 95% stratified-bootstrap interval.

    Returns (iqm, low, high); the resampling is seeded so tables are reproducible.
    """
    arr = _matrix(scores)
    lo, hi = stratified_bootstrap_ci(iqm, arr, reps=reps, confidence=confidence, seed=seed)
    return iqm(arr), lo, hi


def probability_of_improvement(scores_x: np.ndarray, scores_y: np.ndarray) -> float:
    """P(X > Y): for each task, the probability that a random run of X scores above a random run
    of Y (ties count one half; the Mann-Whitney U statistic over n_x * n_y), averaged over tasks.
    Both matrices must have the same tasks (columns)."""
    from rliable import metrics

    x, y = _matrix(scores_x), _matrix(scores_y)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"different task counts: {x.shape[1]} vs {y.shape[1]}")
    return float(metrics.probability_of_improvement(x, y))


def probability_of_improvement_ci(
    scores_x: np.ndarray, scores_y: np.ndarray, *, reps: int = 2000, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """Probability of improvement of X over Y with its stratified-bootstrap interval."""
    p = probability_of_improvement(scores_x, scores_y)
    lo, hi = stratified_bootstrap_ci(
        probability_of_improvement, scores_x, scores_y, reps=reps, confidence=confidence, seed=seed
    )
    return p, lo, hi


def score_matrix(cells: Mapping[str, Sequence[float]], tasks: Sequence[str]) -> np.ndarray | None:
    """Stack per-task score lists into a (num_runs, num_tasks) matrix over `tasks`.

    Every task must be present; when tasks have different numbers of runs, each keeps its first
    min(n) runs (seed order). Returns None when a task is missing.
    """
    cols = [list(cells.get(t, [])) for t in tasks]
    if not cols or any(len(c) == 0 for c in cols):
        return None
    n = min(len(c) for c in cols)
    return np.asarray([c[:n] for c in cols], dtype=float).T


def _matrix(scores: np.ndarray | Sequence) -> np.ndarray:
    arr = np.asarray(scores, dtype=float)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.size == 0:
        raise ValueError(f"expected a non-empty (num_runs, num_tasks) matrix, got shape {arr.shape}")
    return arr
