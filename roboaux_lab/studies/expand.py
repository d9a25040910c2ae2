"""Expansion: a study to its jobs, deterministically.

Order: env-major, then arm (file order), then seed (file order). The i-th job of a study is the
same on every call and every machine, and the store keeps this order as the study's run order
(``study_jobs.position``): the runner claims jobs in it.

Two arms may resolve to one config (an arm asking for a normaliser that cannot act runs the
``none`` job): that job is listed once, where its first arm puts it, and carries the other arm's
label in :attr:`JobSpec.also`, so the store links it to both and each arm's cell is filled.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace

from roboaux_lab.config import RunConfig, make_config, pack_key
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
    """:func:`roboaux_lab.config.pack_key`: jobs with equal keys (they differ only in seed and
    aux-step fields) can train as one pack (:func:`roboaux_lab.studies.packs.plan_packs`)."""
    also: tuple[str, ...] = ()
    """Labels of later arms that resolve to this same job (e.g. "initial, no aux")."""

    @property
    def arms(self) -> tuple[str, ...]:
        """Every arm label this job fills, its own first."""
        return (self.arm, *self.also)

    @property
    def label(self) -> str:
        return f"{self.env} {self.arm} seed {self.seed}"

    @property
    def env_steps(self) -> int:
        """Training env steps (evaluation episodes come on top)."""
        lp = self.config.loop
        return lp.epochs * lp.cycles * lp.rollout_steps


def expand(spec: StudySpec) -> list[JobSpec]:
    """Every job of the study, env-major, then arm, then seed; each config once."""
    jobs: list[JobSpec] = []
    where: dict[str, int] = {}
    for env in spec.envs:
        for arm in spec.arms:
            for seed in spec.seeds:
                cfg = make_config(
                    profile=spec.profile, budget=spec.budget, overrides=spec.overrides(arm, env, seed)
                )
                h = cfg.config_hash()
                if h in where:  # another arm's job (validated as a no-op normaliser at load)
                    first = jobs[where[h]]
                    jobs[where[h]] = replace(first, also=(*first.also, arm.label))
                    continue
                where[h] = len(jobs)
                jobs.append(JobSpec(len(jobs), env, arm.label, seed, cfg, h, pack_key(cfg)))
    return jobs


def cells(jobs: Iterable[JobSpec], arms: Sequence[str] = ()) -> dict[tuple[str, str], list[JobSpec]]:
    """Jobs grouped by (env, arm), in expansion order: the cells of ``study plan``. A job shared by
    two arms is in both cells; ``arms`` (the study's labels in file order) orders the cells of an
    env as the file does, else they come in the order their first job does."""
    out: dict[tuple[str, str], list[JobSpec]] = {}
    for job in jobs:
        for arm in job.arms:
            out.setdefault((job.env, arm), []).append(job)
    if not arms:
        return out
    envs = list(dict.fromkeys(env for env, _ in out))
    rank = {a: i for i, a in enumerate(arms)}
    order = sorted(out, key=lambda k: (envs.index(k[0]), rank.get(k[1], len(rank))))
    return {k: out[k] for k in order}
