"""Cases and runs for test_path_equivalence.py: the jobs the study files resolve to, trained on
one gradient path or another from the same state and on the same batches.

A case is one (study, arm, profile, env) job, as ``roboaux study run`` would resolve it
(:func:`roboaux_lab.studies.expand`), at its first seed. Its computation depends on the env only
through the observation and action sizes, so runs are keyed by the config without its env id
plus those sizes: the cases sharing a key (the same arm in two studies, Humanoid and
HumanoidStandup) share one run.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from roboaux_lab.agent import kernels
from roboaux_lab.agent.ddpg import PackAgent, TrainBatch
from roboaux_lab.agent.envs import make_env
from roboaux_lab.agent.gradients.manual import ManualPath
from roboaux_lab.agent.obs_norm import PackObsNorm
from roboaux_lab.agent.replay import PackReplay
from roboaux_lab.config import PROFILES, RunConfig
from roboaux_lab.stacked import flat_views
from roboaux_lab.studies import expand, load_study, study_files, with_overrides
from roboaux_lab.train.batch import CycleBatches

STUDIES = Path(__file__).resolve().parents[2] / "studies"
ENV_DIMS: dict[str, tuple[int, int]] = {  # (obs, action): gymnasium's spaces (checked by a test)
    "Ant-v5": (105, 8),
    "HalfCheetah-v5": (17, 6),
    "Humanoid-v5": (348, 17),
    "HumanoidStandup-v5": (348, 17),
}
GradPath = tuple[str, str]  # (ddpg.backprop, ROBOAUX_KERNELS)
REFERENCE: GradPath = ("autograd", "torch")
UNDER_TEST: dict[str, GradPath] = {
    "manual-c": ("manual", "c"),
    "manual-torch": ("manual", "torch"),
    "autograd-c": ("autograd", "c"),  # the fused LN + ReLU op inside autograd
}


@dataclass(frozen=True)
class Case:
    id: str
    """study/arm/profile/env, e.g. individual-losses/caus/thesis/Humanoid."""
    cfg: RunConfig
    obs: int
    act: int
    members: int = 1

    @property
    def key(self) -> tuple[str, int, int, int]:
        """What the computation depends on: the config but its env id, the sizes, the pack."""
        anon = replace(self.cfg, env=replace(self.cfg.env, id="-"))
        return anon.config_hash(), self.obs, self.act, self.members

    def with_backprop(self, backprop: str) -> RunConfig:
        return replace(self.cfg, ddpg=replace(self.cfg.ddpg, backprop=backprop))

    def packed(self, members: int) -> Case:
        return replace(self, id=f"{self.id}/pack{members}", members=members)

    @property
    def manual_refusal(self) -> str | None:
        """Why the manual path cannot train this config (None: it can); the probe once per config."""
        key = self.key[0]
        if key not in _REFUSALS:
            _REFUSALS[key] = ManualPath.supports(self.cfg)
        return _REFUSALS[key]


_REFUSALS: dict[str, str | None] = {}


def slug(label: str) -> str:
    """An arm's label as it appears in a case id: "none, caus" -> "none-caus"."""
    return label.replace(", ", "-").replace(" ", "-")


def cases(envs: Sequence[str] | None = None) -> list[Case]:
    """Every arm of every study file under every profile, on the study's envs (or ``envs``).

    An arm whose job is another arm's (a normaliser that cannot act runs the ``none`` job) is
    its own case with that job's config.
    """
    out: list[Case] = []
    for path in study_files(STUDIES):
        base = load_study(path)
        for profile in PROFILES:
            spec = with_overrides(base, profile=profile, envs=envs, seeds=base.seeds[:1])
            for job in expand(spec):
                obs, act = ENV_DIMS[job.env]
                for arm in job.arms:
                    name = f"{spec.name}/{slug(arm)}/{profile}/{job.env.removesuffix('-v5')}"
                    out.append(Case(name, job.config, obs, act))
    return out


# --- batches ------------------------------------------------------------------------------------


def batch(case: Case, index: int, rows: int | None = None) -> TrainBatch:
    """The index-th update batch of a case (-1: the calibration batch of ``rows``), laid out as
    train/batch.py does: normalised, clipped observations (obs0, obs1[, obsk, obsk1] as views
    of obs_all), actions in [-1, 1], O(1) rewards, a few terminal flags and masked-out pairs.
    The same on every path, float32 whatever the default dtype (randn draws other numbers in
    float64)."""
    f32 = torch.float32
    g = torch.Generator().manual_seed(10_007 * (index + 1) + case.obs)
    s, n = case.members, rows or case.cfg.ddpg.batch_size
    pairs = bool(case.cfg.aux.losses)
    parts = 4 if pairs else 2
    x = torch.randn(s, parts * n, case.obs, generator=g, dtype=f32).clamp_(-5.0, 5.0)
    xs = x.split(n, 1)

    def act() -> Tensor:
        return torch.rand(s, n, case.act, generator=g, dtype=f32) * 2 - 1

    return TrainBatch(
        obs0=xs[0],
        obs1=xs[1],
        obsk=xs[2] if pairs else None,
        obsk1=xs[3] if pairs else None,
        act=act(),
        actk=act(),
        rew=torch.randn(s, n, generator=g, dtype=f32),
        rewk=torch.randn(s, n, generator=g, dtype=f32),
        done=(torch.rand(s, n, generator=g, dtype=f32) > 0.95).float(),
        mask=(torch.rand(s, n, generator=g, dtype=f32) > 0.2) if pairs else None,
        obs_all=x,
    )


# --- running a path -----------------------------------------------------------------------------


@contextmanager
def on_path(ops: str) -> Iterator[None]:
    """ROBOAUX_KERNELS = ops for the block (the manual path reads it at every call), in the train
    loop's float mode (flush-to-zero)."""
    old = os.environ.get(kernels.ENV_SWITCH)
    os.environ[kernels.ENV_SWITCH] = ops
    kernels.reset()
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)
        if old is None:
            del os.environ[kernels.ENV_SWITCH]
        else:
            os.environ[kernels.ENV_SWITCH] = old
        kernels.reset()


def c_kernels_missing() -> bool:
    with on_path("c"):
        return kernels.library() is None


def agent(case: Case, backprop: str | None = None) -> PackAgent:
    """A fresh agent of the case (call inside :func:`on_path`), calibrated as the train loop does
    before its first update; on ``backprop`` (None: the path the job's config names)."""
    cfg = case.cfg if backprop is None else case.with_backprop(backprop)
    gens = [torch.Generator().manual_seed(case.cfg.seed + i) for i in range(case.members)]
    ag = PackAgent(cfg, case.obs, case.act, gens)
    if ag.norm.needs_calibration:
        ag.calibrate(_cast(batch(case, -1, rows=case.cfg.norm.init_samples), torch.get_default_dtype()))
    return ag


def _cast(b: TrainBatch, dtype: torch.dtype) -> TrainBatch:
    """``b`` in ``dtype``, obs0..obsk1 still views of obs_all."""
    assert b.obs_all is not None
    if b.obs_all.dtype == dtype:
        return b
    x, n = b.obs_all.to(dtype), b.obs0.shape[1]
    xs = x.split(n, 1)
    return TrainBatch(
        obs0=xs[0],
        obs1=xs[1],
        obsk=xs[2] if b.obsk is not None else None,
        obsk1=xs[3] if b.obsk1 is not None else None,
        **{k: getattr(b, k).to(dtype) for k in ("act", "actk", "rew", "rewk", "done")},
        mask=b.mask,
        obs_all=x,
    )


def update64(case: Case, state: list[dict[str, Any]], index: int) -> Step:
    """The reference path's update in float64 from ``state`` (a float32 agent's member states,
    as a checkpoint holds them) on batch ``index`` cast to float64. Its unit roundoff is 2e-9
    of float32's, so it measures how far float32 rounding itself goes on the case."""
    b = _cast(batch(case, index), torch.float64)
    old = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)  # every tensor the agent makes: parameters, moments, buffers
    try:
        with on_path(REFERENCE[1]):
            ag = agent(case, REFERENCE[0])
            assert ag.nets.critic_bank.dtype == torch.float64
            ag.load_member_states(state)
            return update(ag, b)
    finally:
        torch.set_default_dtype(old)


@dataclass
class Step:
    """One update: the flat gradients each optimiser was given, and every parameter after it."""

    grads: dict[str, list[Tensor]]
    """"main" (actor sets, then critic sets) and "aux" (the separate aux step's sets), (S, P) each."""
    sets: dict[str, list[tuple[str, dict[str, Any]]]]
    """Each set's name ("critic.repr", "critic/predict") and tensor shapes."""
    params: dict[str, Tensor]
    """The banks and heads (every network and target), after the step and the soft update."""
    stats: set[str]
    """The names of the statistics the update reported."""


def params(ag: PackAgent) -> dict[str, Tensor]:
    n = ag.nets
    out = {"repr_bank": n.repr_bank, "actor_bank": n.actor_bank, "critic_bank": n.critic_bank}
    out |= {f"head:{k}": h.flat for k, h in n.heads.items()}
    return {k: v.detach().clone() for k, v in out.items()}


def _set_names(ag: PackAgent) -> dict[int, str]:
    n = ag.nets
    names = {id(h): key for key, h in n.heads.items()}  # "critic/predict"
    for who, net in (("actor", n.actor), ("critic", n.critic)):
        names |= {id(net.repr): f"{who}.repr", id(net.head): f"{who}.head"}
    return names


def update(ag: PackAgent, b: TrainBatch) -> Step:
    """One recorded update of ``ag`` on ``b``, keeping what each optimiser is handed."""
    grads: dict[str, list[Tensor]] = {}
    names = _set_names(ag)
    o = ag.optim
    opts = {"main": (o.main, o.actor_sets + o.critic_sets), "aux": (o.aux, o.aux_sets)}
    sets = {k: [(names[id(f)], f.shapes) for f in fs] for k, (opt, fs) in opts.items() if opt is not None}
    for name, (opt, _) in opts.items():
        if opt is None:
            continue

        def recorded(flats: list[Tensor], name: str = name, step: Callable[..., None] = opt.step) -> None:
            grads[name] = [f.detach().clone() for f in flats]
            step(flats)

        opt.step = recorded  # type: ignore[method-assign]
    try:
        stats = ag.update(b, record=True)
    finally:
        for opt, _ in opts.values():
            if opt is not None:
                del opt.step  # the class's method again
    return Step(grads, sets, params(ag), {k for piece in stats for k in piece.stats})


def train(ag: PackAgent, case: Case, updates: int) -> None:
    for i in range(updates):
        ag.update(batch(case, i))


# --- comparing ----------------------------------------------------------------------------------


def rel(x: Tensor, ref: Tensor) -> Tensor:
    """Per member: ||x - ref|| / ||ref|| over the last axis (x, ref: (S, P))."""
    ref_norm = ref.double().norm(dim=-1)
    assert bool((ref_norm > 0).all()), "a comparison between zeros proves nothing"
    return (x.double() - ref.double()).norm(dim=-1) / ref_norm


def grad_errors(mine: Step, ref: Step, floor: float) -> dict[str, float]:
    """Worst norm-relative error over members, per optimiser set ("critic.repr") and per tensor
    of a set ("critic.repr:repr.0.w"); a tensor's error is taken relative to the larger of its
    norm and ``floor`` x its set's (a tensor whose gradient is nearly zero is compared on its
    set's scale, not its own)."""
    assert mine.grads.keys() == ref.grads.keys(), (sorted(mine.grads), sorted(ref.grads))
    out: dict[str, float] = {}
    for step, flats in ref.grads.items():
        assert len(mine.grads[step]) == len(flats)
        for (name, shapes), m, r in zip(ref.sets[step], mine.grads[step], flats, strict=True):
            label = f"{step}:{name}"
            out[label] = float(rel(m, r).max())
            scale = floor * r.double().norm(dim=-1)
            for key, t in flat_views(r, shapes).items():
                t, u = t.flatten(1).double(), flat_views(m, shapes)[key].flatten(1).double()
                denom = torch.maximum(t.norm(dim=-1), scale)
                out[f"{label}:{key}"] = float(((u - t).norm(dim=-1) / denom).max())
    return out


def same(a: Step, b: Step) -> bool:
    """Bit for bit: every gradient handed to an optimiser and every parameter after."""
    if a.grads.keys() != b.grads.keys() or a.params.keys() != b.params.keys():
        return False
    pairs = [(x, y) for k in b.grads for x, y in zip(a.grads[k], b.grads[k], strict=True)]
    return all(torch.equal(x, y) for x, y in pairs + [(a.params[k], b.params[k]) for k in b.params])


def step_errors(mine: Step, ref: Step, before: dict[str, Tensor]) -> dict[str, float]:
    """Worst relative difference of the parameter steps (after - before), per buffer."""
    return {k: float(rel(mine.params[k] - before[k], ref.params[k] - before[k]).max()) for k in ref.params}


# --- an env's own data (for the drift of whole trajectories) -------------------------------------


def env_batches(case: Case, steps: int = 2_000, seed: int = 0) -> Callable[[], CycleBatches]:
    """A replay of ``steps`` random-action transitions of the case's env, normalised as training
    does; each call gives a batch source drawing the same batches in the same order."""
    env = make_env(case.cfg.env.id)
    rng = np.random.default_rng(seed)
    replay = PackReplay(1, steps, case.obs, case.act)
    stats = PackObsNorm(1, case.obs, case.cfg.ddpg.obs_var_floor, case.cfg.ddpg.obs_clip)
    one = np.array([0])
    obs, _ = env.reset(seed=seed)
    for _ in range(steps):
        act = rng.uniform(-1.0, 1.0, case.act).astype(np.float32)
        nxt, rew, term, trunc, _ = env.step(act)
        o = obs[None].astype(np.float32)
        replay.add_many(one, o, act[None], np.array([rew], np.float32), nxt[None].astype(np.float32),
                        np.array([term]), np.array([trunc]), np.array([0]))  # fmt: skip
        stats.update_many(one, o)
        obs = env.reset()[0] if term or trunc else nxt
    env.close()
    norm = stats.normaliser()
    pairs = bool(case.cfg.aux.losses)
    return lambda: CycleBatches(case.cfg, replay, [np.random.default_rng(seed + 1)], pairs, norm)


def drift(case: Case, source: Callable[[], CycleBatches], path: GradPath, at: list[int]) -> dict[int, float]:
    """How far two independent trajectories (``path`` and the reference, on the same batches)
    are apart after each of ``at`` updates: the worst norm-relative difference of a bank's
    parameters (the networks and targets)."""
    snaps: dict[GradPath, dict[int, dict[str, Tensor]]] = {}
    for p in (path, REFERENCE):
        with on_path(p[1]):
            ag, batches, snaps[p] = agent(case, p[0]), source(), {}
            for i in range(1, max(at) + 1):
                ag.update(batches.train(case.cfg.ddpg.batch_size))
                if i in at:
                    snaps[p][i] = params(ag)
    return {
        i: max(float(rel(snaps[path][i][k], snaps[REFERENCE][i][k]).max()) for k in snaps[REFERENCE][i])
        for i in at
    }
