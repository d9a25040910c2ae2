"""Statistics for the reports (numpy, and scipy's t quantile): bands, IQM, bootstrap CIs, improvement.

Shapes follow rliable's contract (Agarwal et al. 2021, "Deep RL at the edge of the statistical
precipice"; github.com/google-research/rliable): a score matrix is ``(num_runs, num_tasks)``, one
column per task (here: per env), one row per run (seed). Tasks may have different numbers of runs,
so the functions also accept a list of 1-D arrays, one per task. Randomness comes only from an
explicit ``np.random.Generator`` (rliable's StratifiedBootstrap used the global RNG; we do not).

Student's t quantile is ``scipy.stats.t.ppf``; nothing here imports torch.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from functools import lru_cache
from typing import Literal, TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import t as student_t

Band = Literal["t68", "std", "ci95"]
BANDS: dict[str, str] = {
    "t68": "68% t-interval of the mean: mean ± sem·t.ppf(0.84, n−1) (what the thesis plotted)",
    "std": "mean ± sample standard deviation (ddof=1; what the thesis captions say)",
    "ci95": "95% t-interval of the mean: mean ± sem·t.ppf(0.975, n−1)",
}
Scores: TypeAlias = "NDArray[np.float64] | Sequence[ArrayLike]"

# --- Student's t ------------------------------------------------------------------------------


@lru_cache(maxsize=256)
def t_ppf(q: float, df: float) -> float:
    """Quantile of Student's t, ``scipy.stats.t.ppf(q, df)``; NaN for df < 1 or q outside (0, 1).

    Examples:
        t_ppf(0.84, 2) ≈ 1.3116 (the thesis' band factor for 3 seeds), t_ppf(0.975, 1) = tan(0.475π).
    """
    if not (df >= 1) or not 0.0 < q < 1.0:
        return math.nan
    return float(student_t.ppf(q, df))


# --- bands --------------------------------------------------------------------------------------


def band_halfwidth(sd: ArrayLike, n: ArrayLike, band: str) -> NDArray[np.float64]:
    """Half-width of the band around the mean, elementwise.

    Args:
        sd: Sample standard deviations (ddof=1) over seeds, any shape.
        n: Number of seeds behind each value, same shape.
        band: ``t68`` (sem·t.ppf(0.84, n−1), confidence_plotter.py), ``std`` (sd) or ``ci95``
            (sem·t.ppf(0.975, n−1)).

    Returns:
        The half-widths; NaN where n < 2 (one seed has no spread: no band is drawn).
    """
    sd_arr = np.asarray(sd, dtype=float)
    n_arr = np.asarray(n, dtype=float)
    if band not in BANDS:
        raise ValueError(f"unknown band {band!r}; valid: {', '.join(BANDS)}")
    with np.errstate(invalid="ignore", divide="ignore"):
        if band == "std":
            out = sd_arr.copy()
        else:
            q = 0.84 if band == "t68" else 0.975
            factor = np.vectorize(lambda k: t_ppf(q, k - 1.0), otypes=[float])(n_arr) if n_arr.size else n_arr
            out = sd_arr / np.sqrt(n_arr) * factor
    return np.where(n_arr >= 2, out, np.nan)


def mean_band(values: ArrayLike, band: str) -> tuple[float, float, float]:
    """(mean, lower, upper) of one sample (e.g. the seeds' values at one epoch), NaNs dropped."""
    v = np.asarray(values, dtype=float)
    v = v[~np.isnan(v)]
    if v.size == 0:
        return math.nan, math.nan, math.nan
    m = float(v.mean())
    sd = float(v.std(ddof=1)) if v.size > 1 else math.nan
    h = float(band_halfwidth(sd, v.size, band))
    return m, m - h, m + h


# --- aggregates (rliable.metrics) --------------------------------------------------------------


def _tasks(scores: Scores) -> list[NDArray[np.float64]]:
    """A (runs, tasks) matrix or a list of per-task vectors -> list of 1-D float arrays."""
    if isinstance(scores, np.ndarray):
        arr = np.asarray(scores, dtype=float)
        if arr.ndim == 1:
            return [arr]
        if arr.ndim != 2:
            raise ValueError(f"scores must be (num_runs, num_tasks), got shape {arr.shape}")
        return [arr[:, j] for j in range(arr.shape[1])]
    if all(np.ndim(t) == 0 for t in scores):  # a flat list of numbers is one task's runs
        return [np.asarray(scores, dtype=float)]
    return [np.asarray(t, dtype=float).ravel() for t in scores]


def aggregate_mean(scores: Scores) -> float:
    """Mean over all runs and tasks (rliable ``aggregate_mean`` averages per-task means; for one task
    or equal run counts the two agree)."""
    tasks = _tasks(scores)
    return float(np.mean([t.mean() for t in tasks]))


def iqm(scores: Scores) -> float:
    """Interquartile mean: rliable's ``aggregate_iqm`` = ``scipy.stats.trim_mean(x, 0.25, axis=None)``.

    Sort all scores, drop ``int(0.25·N)`` from each end, and average the rest. With N < 4 nothing is
    dropped, so the IQM of 3 seeds is their mean.
    """
    x = np.sort(np.concatenate(_tasks(scores)))
    cut = int(0.25 * x.size)
    return float(x[cut : x.size - cut].mean())


def probability_of_improvement(x: Scores, y: Scores) -> float:
    """P(X > Y): rliable's ``probability_of_improvement``, averaged over tasks.

    Per task it is the Mann-Whitney U statistic of x over y divided by n·m, i.e. the fraction of
    pairs (x_i, y_j) with x_i > y_j, ties counting 1/2; identical samples give exactly 0.5.

    Args:
        x: Scores of the candidate, (num_runs_x, num_tasks) or a list of per-task vectors.
        y: Scores of the baseline, same tasks.
    """
    xs, ys = _tasks(x), _tasks(y)
    if len(xs) != len(ys):
        raise ValueError(f"x has {len(xs)} tasks but y has {len(ys)}")
    return float(np.mean([_poi_task(a[None], b[None])[0] for a, b in zip(xs, ys, strict=True)]))


def _poi_task(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    """Vectorised over resamples: x (R, n), y (R, m) -> (R,) fraction of pairs x > y, ties 1/2."""
    gt = (x[:, :, None] > y[:, None, :]).mean(axis=(1, 2))
    eq = (x[:, :, None] == y[:, None, :]).mean(axis=(1, 2))
    return np.asarray(gt + 0.5 * eq, dtype=float)


# --- stratified bootstrap (rliable.library.StratifiedBootstrap, percentile method) -------------


def _resample(task: NDArray[np.float64], reps: int, rng: np.random.Generator) -> NDArray[np.float64]:
    """(reps, n) resamples of one task's runs, drawn with replacement."""
    return task[rng.integers(0, task.size, size=(reps, task.size))]


def _percentile_ci(samples: NDArray[np.float64], size: float) -> tuple[float, float]:
    alpha = (1.0 - size) / 2.0
    lo, hi = np.percentile(samples, [100 * alpha, 100 * (1 - alpha)])
    return float(lo), float(hi)


def _batched_mean(resamples: list[NDArray[np.float64]]) -> NDArray[np.float64]:
    return np.asarray(np.mean([r.mean(axis=1) for r in resamples], axis=0), dtype=float)


def _batched_iqm(resamples: list[NDArray[np.float64]]) -> NDArray[np.float64]:
    x = np.sort(np.concatenate(resamples, axis=1), axis=1)
    cut = int(0.25 * x.shape[1])
    return np.asarray(x[:, cut : x.shape[1] - cut].mean(axis=1), dtype=float)


STATISTICS: dict[
    str, tuple[Callable[[Scores], float], Callable[[list[NDArray[np.float64]]], NDArray[np.float64]]]
] = {
    "mean": (aggregate_mean, _batched_mean),
    "iqm": (iqm, _batched_iqm),
}


def stratified_bootstrap_ci(
    scores: Scores,
    statistic: str,
    *,
    rng: np.random.Generator,
    reps: int = 10_000,
    size: float = 0.95,
) -> tuple[float, float, float]:
    """Point estimate and percentile-bootstrap CI of ``statistic`` ("mean" or "iqm").

    Runs are resampled with replacement *within* each task (stratified by task), as rliable's
    ``StratifiedBootstrap`` does; with one task this is the plain bootstrap over seeds.

    Args:
        scores: (num_runs, num_tasks) or a list of per-task run vectors (no NaNs).
        statistic: "mean" or "iqm".
        rng: The only source of randomness: the same generator state gives the same CI.
        reps: Bootstrap replications.
        size: Confidence level of the interval.

    Returns:
        (point, lower, upper); lower <= point <= upper is not guaranteed by the percentile method in
        general, but holds for these statistics on the tiny samples used here.
    """
    point_fn, batched = STATISTICS[statistic]
    tasks = _tasks(scores)
    if any(t.size == 0 for t in tasks):
        raise ValueError("every task needs at least one run")
    point = point_fn(tasks)
    samples = batched([_resample(t, reps, rng) for t in tasks])
    lo, hi = _percentile_ci(samples, size)
    return point, lo, hi


def poi_bootstrap_ci(
    x: Scores,
    y: Scores,
    *,
    rng: np.random.Generator,
    reps: int = 10_000,
    size: float = 0.95,
) -> tuple[float, float, float]:
    """Probability of improvement of x over y with a stratified percentile-bootstrap CI.

    x's and y's runs are resampled independently within each task (rliable
    ``get_interval_estimates`` on ``probability_of_improvement``); the per-task probabilities are
    averaged over tasks in each replication.

    Returns:
        (point, lower, upper).
    """
    xs, ys = _tasks(x), _tasks(y)
    point = probability_of_improvement(xs, ys)
    per_task = [
        _poi_task(_resample(a, reps, rng), _resample(b, reps, rng)) for a, b in zip(xs, ys, strict=True)
    ]
    lo, hi = _percentile_ci(np.mean(per_task, axis=0), size)
    return point, lo, hi


def difference_bootstrap_ci(
    x: Scores,
    y: Scores,
    *,
    rng: np.random.Generator,
    reps: int = 10_000,
    size: float = 0.95,
) -> tuple[float, float, float]:
    """Mean of x minus mean of y (per task, then averaged over tasks) with a stratified bootstrap CI.

    x's and y's runs are resampled independently within each task, as in :func:`poi_bootstrap_ci`;
    unpaired, because two arms' runs of one seed share only their start.

    Returns:
        (point, lower, upper) of the percentile interval.
    """
    xs, ys = _tasks(x), _tasks(y)
    if len(xs) != len(ys):
        raise ValueError(f"x has {len(xs)} tasks but y has {len(ys)}")
    if any(t.size == 0 for t in (*xs, *ys)):
        raise ValueError("every task needs at least one run")
    point = float(np.mean([a.mean() - b.mean() for a, b in zip(xs, ys, strict=True)]))
    per_task = [
        _resample(a, reps, rng).mean(axis=1) - _resample(b, reps, rng).mean(axis=1)
        for a, b in zip(xs, ys, strict=True)
    ]
    lo, hi = _percentile_ci(np.mean(per_task, axis=0), size)
    return point, lo, hi


def distinct_resamples(n: int) -> int:
    """How many different multisets a bootstrap of n runs can draw: C(2n−1, n) (10 for n = 3)."""
    return math.comb(2 * n - 1, n)
