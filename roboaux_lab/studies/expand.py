"""Expansion: a study to its jobs, deterministically.

Order: env-major, then arm (file order), then seed (file order). The i-th job of a study is the
same on every call and every machine, and the store keeps this order as the study's run order
(``study_jobs.position``): the runner claims jobs in it.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from roboaux_lab.config import RunConfig, make_config
from roboaux_lab.studies.spec import StudySpec


@dataclass(frozen=True, slots=True)
class JobSpec:
    """One (env, arm, seed) of a study, resolved to its config."""

    position: int
    env: str
    arm: str
    seed: int
    config: RunConfig
    hash: str
    """The config hash: the job's identity in the store (shared by every study that asks for it)."""
    pack_key: str
    """The hash of the config without its seed: jobs with equal keys can train as one pack."""

    @property
    def label(self) -> str:
        return f"{self.env} {self.arm} seed {self.seed}"

    @property
    def env_steps(self) -> int:
        """Training env steps (evaluation episodes come on top)."""
        lp = self.config.loop
        return lp.epochs * lp.cycles * lp.rollout_steps


def expand(spec: StudySpec) -> list[JobSpec]:
    """Every job of the study, env-major, then arm, then seed."""
    jobs: list[JobSpec] = []
    for env in spec.envs:
        for arm in spec.arms:
            for seed in spec.seeds:
                cfg = make_config(
                    profile=spec.profile, budget=spec.budget, overrides=spec.overrides(arm, env, seed)
                )
                jobs.append(
                    JobSpec(
                        len(jobs),
                        env,
                        arm.label,
                        seed,
                        cfg,
                        cfg.config_hash(),
                        cfg.without_seed().config_hash(),
                    )
                )
    return jobs


def cells(jobs: Iterable[JobSpec]) -> dict[tuple[str, str], list[JobSpec]]:
    """Jobs grouped by (env, arm), in expansion order: the cells of ``study plan``."""
    out: dict[tuple[str, str], list[JobSpec]] = {}
    for job in jobs:
        out.setdefault((job.env, job.arm), []).append(job)
    return out
