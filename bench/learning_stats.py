"""bench/learning.py's statistics: the runs, their means with 95% bootstrap CIs, ratios and
differences of means (NumPy only)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

PROFILES = ("sb3", "thesis", "code")
SB3 = "SB3 DDPG"


@dataclass
class Run:
    name: str  # SB3, or a roboaux profile
    seed: int
    final: float  # mean return of the last 100 training episodes
    episodes: int
    eval_return: float
    seconds: float


def bootstrap_mean_ci(x: np.ndarray, rng: np.random.Generator, n: int = 10_000) -> tuple[float, float]:
    """95% percentile bootstrap CI of the mean over seeds."""
    idx = rng.integers(0, len(x), size=(n, len(x)))
    means = x[idx].mean(1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return float(lo), float(hi)


def bootstrap_ratio_ci(
    a: np.ndarray, b: np.ndarray, rng: np.random.Generator, n: int = 10_000
) -> tuple[float, float]:
    """95% percentile bootstrap CI of mean(a) / mean(b), seeds resampled on each side."""
    ma = a[rng.integers(0, len(a), size=(n, len(a)))].mean(1)
    mb = b[rng.integers(0, len(b), size=(n, len(b)))].mean(1)
    lo, hi = np.percentile(ma / mb, [2.5, 97.5])
    return float(lo), float(hi)


def bootstrap_diff_ci(
    a: np.ndarray, b: np.ndarray, rng: np.random.Generator, n: int = 10_000
) -> tuple[float, float]:
    """95% percentile bootstrap CI of mean(a) - mean(b), seeds resampled on each side (meaningful
    where a mean is <= 0 and the ratio is not)."""
    ma = a[rng.integers(0, len(a), size=(n, len(a)))].mean(1)
    mb = b[rng.integers(0, len(b), size=(n, len(b)))].mean(1)
    lo, hi = np.percentile(ma - mb, [2.5, 97.5])
    return float(lo), float(hi)


def variant_name(profile: str, sets: dict[str, str]) -> str:
    """``thesis+bf16`` for the thesis profile with net.matmul=bf16: the set values, joined."""
    return "+".join([profile, *sets.values()])


def summarise(runs: list[Run], variants: dict[str, str] | None = None) -> dict[str, Any]:
    """Per run name: mean and 95% CI; the profiles' ratio to SB3; each variant's ratio to its
    profile (``variants``: variant name -> profile)."""
    rng = np.random.default_rng(0)
    by: dict[str, list[Run]] = {}
    for r in runs:
        by.setdefault(r.name, []).append(r)
    out: dict[str, Any] = {}
    for name, rs in by.items():
        x = np.array([r.final for r in sorted(rs, key=lambda r: r.seed)])
        ok = x[np.isfinite(x)]
        ci = bootstrap_mean_ci(ok, rng) if len(ok) > 1 else (float("nan"), float("nan"))
        out[name] = {"mean": float(ok.mean()) if len(ok) else float("nan"), "ci95": ci, "runs": len(ok)}
    if SB3 in by:
        ref = np.array([r.final for r in by[SB3]])
        for name in PROFILES:
            if name in by:
                mine = np.array([r.final for r in by[name]])
                ratio = float(mine.mean() / ref.mean())
                ci = bootstrap_ratio_ci(mine, ref, rng) if len(mine) > 1 else (float("nan"), float("nan"))
                out[name]["ratio_to_sb3"] = ratio
                out[name]["ratio_ci95"] = ci
    for name, base in (variants or {}).items():
        if name in by and base in by:
            mine = np.array([r.final for r in by[name]])
            ref = np.array([r.final for r in by[base]])
            ci = bootstrap_ratio_ci(mine, ref, rng) if len(mine) > 1 else (float("nan"), float("nan"))
            out[name].update(base=base, ratio_to_base=float(mine.mean() / ref.mean()), ratio_to_base_ci95=ci)
            diff_ci = bootstrap_diff_ci(mine, ref, rng) if len(mine) > 1 else (float("nan"), float("nan"))
            out[name].update(diff_to_base=float(mine.mean() - ref.mean()), diff_to_base_ci95=diff_ci)
    return out
