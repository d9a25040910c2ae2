"""Stores with known final returns for the claims tests (tests/reports, tests/commands).

Every run logs one constant return per epoch, so each run's final score is known exactly.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable

from report_helpers import EPOCHS, KEY, cfg

from roboaux_lab.db import RunStore
from roboaux_lab.reports.roles import THESIS_ENVS

IL = {
    "no aux": [],
    "tc": ["tc"],
    "prop": ["prop"],
    "caus": ["caus"],
    "repeat": ["repeat"],
    "predict": ["predict"],
}
Score = Callable[[str, str, int], float | None]


def store_study(
    url: str,
    study: str,
    arms: dict[str, dict[str, object]],
    envs: list[str],
    score: Score,
    *,
    seeds: tuple[int, ...] = (0, 1, 2),
    labels: Callable[[str], str] = lambda a: a,
    failed: Callable[[str, str, int], bool] = lambda a, e, s: False,
) -> None:
    """Store ``study@smoke``: every (env, arm, seed) whose ``score`` is not None, a constant return
    per epoch, with a spec holding the file labels (the jobs may carry other ``labels``)."""
    name = f"{study}@smoke"
    spec = {
        "name": study,
        "seeds": list(seeds),
        "arms": [{"label": a, "overrides": o} for a, o in arms.items()],
    }
    with RunStore(url) as store:
        store.ensure_study(name, json.dumps(spec))
        cells = [(e, a, s) for e in envs for a in arms for s in seeds if score(a, e, s) is not None]
        cfgs = [cfg(e, list(arms[a].get("aux.losses", [])), s, **rest(arms[a])) for e, a, s in cells]
        store.add_jobs(cfgs, name, [labels(a) for _, a, _ in cells])
        by_hash = {c.config_hash(): cell for c, cell in zip(cfgs, cells, strict=True)}
        while jobs := store.claim_next(name, "w", os.getpid(), "host", pack_max=1):
            (job,) = jobs
            env, arm, seed = by_hash[job.job_hash]
            for epoch in range(1, EPOCHS + 1):
                store.log_epoch(job.attempt_id, epoch, {KEY: float(score(arm, env, seed) or 0.0)})
            store.finish_attempt(job.attempt_id, "failed" if failed(arm, env, seed) else "succeeded")


def rest(overrides: dict[str, object]) -> dict[str, object]:
    return {k: v for k, v in overrides.items() if k != "aux.losses"}


def individual(arm: str, env: str, seed: int) -> float | None:
    """Ant: prop clearly helps (+100), predict is no aux to 0.1%; HalfCheetah: caus clearly hurts
    (its claim is helps); Humanoid: caus overlaps no aux; HumanoidStandup: only no aux is stored."""
    noise = (0.0, 1.0, 2.0)[seed]
    base = {"Ant-v5": 1000.0, "HalfCheetah-v5": 500.0, "Humanoid-v5": 300.0, "HumanoidStandup-v5": 9e4}[env]
    if env == "HumanoidStandup-v5":
        return base + noise if arm == "no aux" else None
    if env == "Humanoid-v5" and arm == "caus":
        return base + (-20.0, 0.0, 20.0)[seed]
    shift = {("Ant-v5", "prop"): 100.0, ("HalfCheetah-v5", "caus"): -100.0}.get((env, arm), 0.0)
    return base + shift + (noise * 0.5 if arm == "predict" else 10 * noise)


def build_known(url: str) -> str:
    """individual-losses@smoke with the returns of :func:`individual`; Ant's tc seed 2 failed."""
    store_study(
        url,
        "individual-losses",
        {a: {"aux.losses": ls} for a, ls in IL.items()},
        list(THESIS_ENVS),
        individual,
        failed=lambda a, e, s: (a, e, s) == ("tc", "Ant-v5", 2),
    )
    return url
