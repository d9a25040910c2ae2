"""A small store with known curves, shaped like the thesis' studies (for the report tests).

Curves are exact functions of (arm, seed, epoch), so the tests can recompute every plotted mean and
band edge by hand. Configs come from ``apply_overrides`` (``make_config`` would import torch).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from typing import Any

from roboaux_lab.config import BUDGETS, RunConfig, apply_overrides
from roboaux_lab.db import RunStore, init_db

KEY = "rollout/return_history"
EPOCHS = 4
SEEDS = (0, 1, 2)
ARM_BASE = {"no aux": 100.0, "tc": 200.0, "caus": 300.0, "all": 400.0}


def cfg(env: str, losses: Sequence[str], seed: int, **overrides: Any) -> RunConfig:
    return apply_overrides(
        RunConfig(budget="smoke"),
        {
            **BUDGETS["smoke"],
            "loop.epochs": EPOCHS,
            "seed": seed,
            "env.id": env,
            "aux.losses": list(losses),
            **overrides,
        },
    )


def value(arm: str, seed: int, epoch: int) -> float:
    """Seeds 0, 1, 2 sit at +0, +1, +4 from the arm's line: a known, non-zero spread."""
    return ARM_BASE[arm] + 10.0 * epoch + seed**2


def claim_all(
    store: RunStore,
    study: str,
    metrics: Callable[[RunConfig, int], dict[str, float]],
    end: Callable[[RunConfig], str] = lambda c: "succeeded",
    limit: int | None = None,
) -> int:
    """Claim the study's jobs one by one, log EPOCHS epochs of ``metrics(cfg, epoch)``, end them."""
    n = 0
    while (limit is None or n < limit) and (
        jobs := store.claim_next(study, "w", os.getpid(), "host", pack_max=1)
    ):
        (job,) = jobs
        c = job.config()
        for epoch in range(1, EPOCHS + 1):
            store.log_epoch(job.attempt_id, epoch, metrics(c, epoch))
        state = end(c)
        store.finish_attempt(job.attempt_id, state, error="boom" if state == "failed" else None)
        n += 1
    return n


def arm_of(c: RunConfig) -> str:
    losses = set(c.aux.losses)
    return "no aux" if not losses else "all" if len(losses) == 4 else next(iter(losses))


def build(url: str) -> str:
    """Four studies: individual-losses (2 envs, cells missing), joint-losses, actor-critic, normalisers."""
    init_db(url)
    with RunStore(url) as st:
        # individual-losses: Ant {no aux, tc, caus} x 3 seeds; Humanoid {no aux, caus} x 3 seeds + one
        # failed caus seed and one pending one. HalfCheetah and HumanoidStandup: nothing.
        cfgs, arms = [], []
        for env, losses in [("Ant-v5", [[], ["tc"], ["caus"]]), ("Humanoid-v5", [[], ["caus"]])]:
            for ls in losses:
                for s in SEEDS:
                    cfgs.append(cfg(env, ls, s))
                    arms.append(" my arm " + ("+".join(ls) or "baseline"))  # labels are NOT the roles
        cfgs += [cfg("Humanoid-v5", ["caus"], 3), cfg("Humanoid-v5", ["caus"], 4)]
        arms += [" my arm caus", " my arm caus"]
        st.add_jobs(cfgs, "individual-losses", arms)
        claim_all(
            st,
            "individual-losses",
            lambda c, e: {KEY: value(arm_of(c), c.seed, e), "grads/actor": 0.5},
            end=lambda c: "failed" if c.seed == 3 else "succeeded",
            limit=len(cfgs) - 1,
        )
        # joint-losses: Humanoid {no aux, all} x seeds 1, 2 with aux values
        cfgs = [cfg("Humanoid-v5", ls, s) for ls in ([], ["tc", "prop", "caus", "repeat"]) for s in (1, 2)]
        st.add_jobs(cfgs, "joint-losses", ["no aux", "no aux", "all", "all"])

        def joint(c: RunConfig, e: int) -> dict[str, float]:
            m = {KEY: value(arm_of(c), c.seed, e)}
            if c.aux.losses:
                m |= {
                    f"aux/critic/{loss}": (i + 1) * c.seed / e
                    for i, loss in enumerate(["tc", "prop", "caus", "repeat"])
                }
            return m

        claim_all(st, "joint-losses", joint)
        # actor-critic: Humanoid caus on actor / critic / both + no aux, one seed
        cfgs = [cfg("Humanoid-v5", [], 0)] + [
            cfg("Humanoid-v5", ["caus"], 0, **{"aux.apply_to": a}) for a in ("actor", "critic", "both")
        ]
        st.add_jobs(cfgs, "actor-critic", ["none", "a", "c", "b"])
        claim_all(
            st,
            "actor-critic",
            lambda c, e: {
                KEY: e
                * (1.0 + ("actor", "critic", "both").index(c.aux.apply_to) if c.aux.losses else e * 0.5)
            },
        )
        # normalisers: Humanoid, {none, clip} x {no aux, caus}, 2 seeds; grads known
        cfgs, arms = [], []
        for norm in ("none", "clip"):
            for ls in ([], ["caus"]):
                for s in (0, 1):
                    cfgs.append(cfg("Humanoid-v5", ls, s, **{"norm.name": norm}))
                    arms.append(norm + (" + caus" if ls else ""))
        st.add_jobs(cfgs, "normalisers", arms)

        def grads(c: RunConfig, e: int) -> dict[str, float]:
            m = {KEY: float(e + c.seed), "grads/actor": 1e-3 * (1 + c.seed), "grads/critic": 1e-1 * e}
            return m | ({"grads/aux": 1e-6 * (1 + c.seed)} if c.aux.losses else {})

        claim_all(st, "normalisers", grads)
    return url


def t_84_df2() -> float:
    """t.ppf(0.84, 2) by hand: for 2 degrees of freedom t_p = (2p-1) / sqrt(2 p (1-p))."""
    p = 0.84
    return (2 * p - 1) / math.sqrt(2 * p * (1 - p))
