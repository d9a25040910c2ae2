"""A sweep's search as Optuna sees it: distributions, suggestions, the sampler and the pruner.

Every sampler and pruner setting comes from the sweep file (defaults filled in at load), never
from Optuna's own defaults, which moved between versions.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from roboaux_lab.studies.sweep import SweepSpec
from roboaux_lab.studies.sweep_search import Dist, Settings

if TYPE_CHECKING:
    import optuna


def distribution(d: Dist) -> optuna.distributions.BaseDistribution:
    from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution

    if d.kind == "categorical":
        return CategoricalDistribution(list(d.choices))
    assert d.low is not None and d.high is not None
    if d.kind == "int":
        return IntDistribution(int(d.low), int(d.high), log=d.log, step=d.step or 1)
    return FloatDistribution(float(d.low), float(d.high), log=d.log)


def suggest(trial: optuna.Trial, sweep: SweepSpec) -> dict[str, Any]:
    """Every search key's value for this trial, in search order. A value already in the trial
    (an enqueued trial, or one a killed tuner had asked) is returned as it is."""
    out: dict[str, Any] = {}
    for d in sweep.search:
        if d.kind == "categorical":
            out[d.key] = trial.suggest_categorical(d.key, list(d.choices))
        elif d.kind == "int":
            assert d.low is not None and d.high is not None
            out[d.key] = trial.suggest_int(d.key, int(d.low), int(d.high), step=d.step or 1, log=d.log)
        else:
            assert d.low is not None and d.high is not None
            out[d.key] = trial.suggest_float(d.key, float(d.low), float(d.high), log=d.log)
    return out


def session_seed(seed: int, trials_before: int) -> int:
    """The sampler's seed for a tuner session that starts after ``trials_before`` trials: the
    file's seed for a fresh sweep, else one derived from both, so that a resumed sweep does not
    draw its first random trials again."""
    if trials_before == 0:
        return seed
    return int(np.random.SeedSequence([seed, trials_before]).generate_state(1)[0])


def make_sampler(settings: Settings, trials_before: int = 0) -> optuna.samplers.BaseSampler:
    import optuna

    s = dict(settings.settings)
    seed = session_seed(int(s.pop("seed")), trials_before)
    if settings.name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    return optuna.samplers.TPESampler(
        seed=seed,
        multivariate=bool(s["multivariate"]),
        constant_liar=bool(s["constant_liar"]),
        n_startup_trials=int(s["n_startup_trials"]),
        n_ei_candidates=int(s["n_ei_candidates"]),
    )


def make_pruner(settings: Settings) -> optuna.pruners.BasePruner:
    import optuna

    s: Mapping[str, Any] = settings.settings
    if settings.name == "median":
        from roboaux_lab.tune.pruners import CurrentPercentilePruner

        # "best" is Optuna's MedianPruner; "current" ours (see roboaux_lab.tune.pruners)
        cls = CurrentPercentilePruner if s["compare"] == "current" else optuna.pruners.MedianPruner
        return cls(
            n_startup_trials=s["n_startup_trials"],
            n_warmup_steps=s["n_warmup_steps"],
            interval_steps=s["interval_steps"],
            n_min_trials=s["n_min_trials"],
        )
    if settings.name == "hyperband":
        return optuna.pruners.HyperbandPruner(
            min_resource=s["min_resource"],
            max_resource=s["max_resource"],
            reduction_factor=s["reduction_factor"],
        )
    return optuna.pruners.NopPruner()


def describe(settings: Settings) -> str:
    """A sampler's or pruner's one canonical line, as trials record it: its name, then every
    setting (``compare`` first, as it names median's rule; the rest in the file's default order)."""
    items = sorted(settings.settings.items(), key=lambda kv: kv[0] != "compare")  # stable
    text = (f"{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in items)
    return " ".join([settings.name, *text])
