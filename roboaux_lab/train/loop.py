"""The epoch loop (baselines ``training.train``) for a pack of members trained in lockstep.

epoch = cycles x (rollout_steps env steps for every member, then train_steps updates);
the first ``warmup_cycles`` cycles only collect data. Every member has its own env, replay
slice, observation statistics, noise scale, RNGs and optimiser state; a pack of S gives each
member the curve it gets alone. A member whose losses turn non-finite is frozen and reported as
diverged; the rest go on. At the end of each epoch every active member's metrics go to the sink
and then its checkpoint is written, so a resumed member replays at most one epoch (and
overwrites its metrics with identical values).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from roboaux_lab.agent.acting import NumpyActor
from roboaux_lab.agent.ddpg import PackAgent, TrainBatch
from roboaux_lab.agent.envs import action_scaler, env_dims, get_env_state, make_env, set_env_state
from roboaux_lab.agent.networks import actor
from roboaux_lab.agent.noise import PackParamNoise
from roboaux_lab.agent.obs_norm import PackObsNorm, normalise
from roboaux_lab.agent.replay import PackReplay, done_flags
from roboaux_lab.config import RunConfig
from roboaux_lab.train import checkpoint as ckpt
from roboaux_lab.train.sink import MetricSink

EVAL_SEED_OFFSET = 1_000_003  # eval episodes never share the training env's reset seeds


class PackError(ValueError):
    """Members that cannot share a pack (they must differ only in seed)."""


@dataclass
class MemberRuntime:
    """The per-member bookkeeping that is not a tensor of the agent."""

    obs: np.ndarray
    episode: int = 0
    ep_return: float = 0.0
    ep_len: int = 0
    history: deque[float] = field(default_factory=lambda: deque(maxlen=100))
    all_returns_sum: float = 0.0
    episodes: int = 0
    total_steps: int = 0
    duration: float = 0.0
    active: bool = True


@dataclass
class PackResult:
    states: list[str]
    """Per member: succeeded, diverged or interrupted."""
    last_epoch: list[int]


class PackTrainer:
    def __init__(self, cfgs: list[RunConfig], sink: MetricSink, workdirs: list[Path] | None = None) -> None:
        if not cfgs:
            raise PackError("a pack needs at least one member")
        shared = {c.without_seed().config_hash() for c in cfgs}
        if len(shared) != 1:
            raise PackError("pack members must differ only in seed")
        self.cfgs, self.cfg, self.sink = cfgs, cfgs[0], sink
        # Adam's second moments and tiny gradients drift into denormal floats, which x86 runs
        # ~100x slower: without this an epoch got 60% slower by epoch 4. Deterministic still.
        torch.set_flush_denormal(True)
        self.workdirs = workdirs
        cfg, n = self.cfg, len(cfgs)
        self.envs = [make_env(cfg.env.id, cfg.env.kwargs) for _ in cfgs]
        self.eval_envs = [make_env(cfg.env.id, cfg.env.kwargs) for _ in cfgs] if cfg.loop.eval_every else []
        self.obs_dim, self.act_dim = env_dims(self.envs[0])
        self.centre, self.half = action_scaler(self.envs[0])
        self.gens = [torch.Generator().manual_seed(c.seed) for c in cfgs]
        self.rngs = [np.random.default_rng(c.seed) for c in cfgs]
        self.agent = PackAgent(cfg, self.obs_dim, self.act_dim, self.gens)
        self.replay = PackReplay(n, cfg.ddpg.replay_size, self.obs_dim, self.act_dim)
        self.obs_norm = PackObsNorm(n, self.obs_dim, cfg.ddpg.obs_var_floor, cfg.ddpg.obs_clip)
        d = cfg.ddpg
        self.noise = PackParamNoise(n, d.noise_initial_std, d.noise_desired_std, d.noise_coef)
        self.pert = {k: v.detach().clone() for k, v in self.agent.actor.items()}
        self.acting = NumpyActor(self.pert)  # views of pert: it follows every re-perturbation
        self.epoch = 0  # epochs finished
        self.cycles_done = 0
        self.train_steps = 0
        self.calibrated = False
        self.replay_saved = [{"count": 0, "final_count": 0, "rows": 0, "final_rows": 0} for _ in cfgs]
        self.members = [MemberRuntime(obs=np.zeros(self.obs_dim, np.float32)) for _ in cfgs]
        if workdirs is not None and all(ckpt.has_checkpoint(w) for w in workdirs):
            self._resume(workdirs)
        else:
            for s, (env, c) in enumerate(zip(self.envs, cfgs, strict=True)):
                obs, _ = env.reset(seed=c.seed)
                self.members[s].obs = obs.astype(np.float32)
                self.noise.perturb_member(self.agent.actor, self.pert, s, self.gens[s])
            for env, c in zip(self.eval_envs, cfgs, strict=False):
                env.reset(seed=c.seed + EVAL_SEED_OFFSET)

    # --- main loop ----------------------------------------------------------------------------

    def run(self, should_stop: Callable[[], bool] | None = None) -> PackResult:
        torch.set_grad_enabled(True)
        lp = self.cfg.loop
        states = ["interrupted"] * len(self.cfgs)
        while self.epoch < lp.epochs and any(m.active for m in self.members):
            self._epoch()
            if should_stop is not None and should_stop():
                break
        for s, m in enumerate(self.members):
            if not m.active:
                states[s] = "diverged"
            elif self.epoch >= lp.epochs:
                states[s] = "succeeded"
                self.sink.member_ended(s, "succeeded", self.epoch, None)
        return PackResult(states, [self.epoch] * len(self.cfgs))

    def _epoch(self) -> None:
        lp, epoch = self.cfg.loop, self.epoch + 1
        t0 = time.perf_counter()
        acc = _Acc(len(self.members))
        diverged: dict[int, str] = {}
        ep_returns: list[list[float]] = [[] for _ in self.members]
        ep_lengths: list[list[int]] = [[] for _ in self.members]
        actions: list[list[np.ndarray]] = [[] for _ in self.members]
        updates = 0
        for c in range(lp.cycles):
            self._rollout(ep_returns, ep_lengths, actions)
            self.cycles_done += 1
            if self.cycles_done <= lp.warmup_cycles:
                continue
            last = c == lp.cycles - 1
            acc = _Acc(
                len(self.members)
            )  # train/*, aux/*, grads/*: means over the epoch's last cycle, as coded
            updates += self._train_cycle(acc, grads=last, diagnose=last and lp.diag_every_epoch)
            self._check_divergence(acc, epoch, diverged)
        duration = time.perf_counter() - t0
        evals = self._evaluate(epoch)
        for s, m in enumerate(self.members):
            if not m.active and s not in diverged:
                continue
            m.duration += duration
            metrics = self._metrics(s, acc, ep_returns[s], ep_lengths[s], actions[s], duration, updates)
            if s in evals:
                rets, lens = evals[s]
                metrics["eval/return"] = float(np.mean(rets))
                metrics["eval/length"] = float(np.mean(lens))
                self.sink.log_episodes(s, epoch, "eval", rets, lens)
            self.sink.log_epoch(s, epoch, metrics)
            if s in diverged:
                self.sink.member_ended(s, "diverged", epoch, diverged[s])
        self.epoch = epoch
        if self.workdirs is not None:
            for s, m in enumerate(self.members):
                if m.active:
                    state = self._member_state(s)
                    path = ckpt.save_member(self.workdirs[s], state, self.replay, s)
                    self.replay_saved[s] = state["replay_saved"]  # the next epoch appends after these
                    self.sink.checkpointed(s, epoch, path)

    # --- acting -------------------------------------------------------------------------------

    def _act(self) -> np.ndarray:
        mean, std = self.obs_norm.mean_std()
        obs = np.stack([m.obs for m in self.members])
        x = np.clip((obs - mean) / std, -self.cfg.ddpg.obs_clip, self.cfg.ddpg.obs_clip).astype(np.float32)
        return np.clip(self.acting.act(x), -1.0, 1.0)

    def _rollout(
        self, ep_returns: list[list[float]], ep_lengths: list[list[int]], actions: list[list[np.ndarray]]
    ) -> None:
        for _ in range(self.cfg.loop.rollout_steps):
            acts = self._act()
            idx: list[int] = []
            step: list[tuple[np.ndarray, np.ndarray, float, bool, bool, int]] = []
            for s, m in enumerate(self.members):
                if not m.active:
                    continue
                a = acts[s]
                obs1, r, term, trunc, _ = self.envs[s].step(self.centre + self.half * a)
                obs1 = obs1.astype(np.float32)
                r = float(r)
                idx.append(s)
                step.append((m.obs, obs1, r, bool(term), bool(trunc), m.episode))
                actions[s].append(a)
                m.ep_return += r
                m.ep_len += 1
                m.total_steps += 1
                m.obs = obs1
                if term or trunc:
                    ep_returns[s].append(m.ep_return)
                    ep_lengths[s].append(m.ep_len)
                    m.history.append(m.ep_return)
                    m.all_returns_sum += m.ep_return
                    m.episodes += 1
                    m.episode += 1
                    m.ep_return, m.ep_len = 0.0, 0
                    m.obs = self.envs[s].reset()[0].astype(np.float32)
                    self.noise.perturb_member(self.agent.actor, self.pert, s, self.gens[s])
            if idx:  # the members' transitions stored at once, one array op per field
                members = np.array(idx)
                o0, o1, rew, term_, trunc_, ep = zip(*step, strict=True)
                obs0 = np.stack(o0)
                self.replay.add_many(
                    members,
                    obs0,
                    acts[members],
                    np.array(rew, np.float32),
                    np.stack(o1),
                    np.array(term_),
                    np.array(trunc_),
                    np.array(ep),
                )
                self.obs_norm.update_many(members, obs0)

    # --- training -----------------------------------------------------------------------------

    def _batch(self, batch_size: int) -> TrainBatch:
        cfg, rp = self.cfg, self.replay
        sample = rp.sample(
            self.rngs,
            batch_size,
            cfg.aux.pair_min,
            cfg.aux.pair_max,
            legacy_range=cfg.fidelity.legacy_pair_range,
            cross_episodes=not cfg.fidelity.pairs_same_episode,
        )
        rows = np.arange(len(self.members))[:, None]
        j, k = sample.j, sample.k
        parts = [rp.obs[rows, j], rp.next_obs(j)]
        if self.agent.pairs:
            parts += [rp.obs[rows, k], rp.next_obs(k)]
        x = normalise(
            torch.from_numpy(np.concatenate(parts, 1)), self._mean, self._inv_std, cfg.ddpg.obs_clip
        )
        xs = x.split(batch_size, 1)
        done = done_flags(rp.term[rows, j], rp.trunc[rows, j], cfg.fidelity.timeout_is_terminal)
        return TrainBatch(
            obs0=xs[0],
            obs1=xs[1],
            obsk=xs[2] if self.agent.pairs else None,
            obsk1=xs[3] if self.agent.pairs else None,
            act=torch.from_numpy(rp.act[rows, j]),
            actk=torch.from_numpy(rp.act[rows, k]),
            rew=torch.from_numpy(rp.rew[rows, j]),
            rewk=torch.from_numpy(rp.rew[rows, k]),
            done=torch.from_numpy(done.astype(np.float32)),
            mask=torch.from_numpy(sample.mask) if self.agent.pairs else None,
            obs_all=x,
        )

    def _train_cycle(self, acc: _Acc, grads: bool, diagnose: bool) -> int:
        cfg = self.cfg
        self._mean, self._inv_std = self.obs_norm.normaliser()  # fixed while training
        active = np.array([m.active for m in self.members])
        if not self.calibrated and self.agent.norm.needs_calibration:
            self.agent.calibrate(self._batch(cfg.norm.init_samples))
        self.calibrated = True
        n = cfg.loop.train_steps
        for i in range(n):
            if self.train_steps % cfg.ddpg.noise_adapt_interval == 0:
                idx = self.replay.sample_plain(self.rngs, cfg.ddpg.batch_size)
                obs = normalise(
                    torch.from_numpy(self.replay.obs[np.arange(len(self.members))[:, None], idx]),
                    self._mean,
                    self._inv_std,
                    cfg.ddpg.obs_clip,
                )
                with torch.no_grad():
                    acc.add_noise(self.noise.adapt(self.agent.actor, obs, self.gens, active))
            stats = self.agent.update(
                self._batch(cfg.ddpg.batch_size), record=grads, diagnose=diagnose and i == n - 1
            )
            acc.add(stats)
            self.train_steps += 1
        return n

    def _check_divergence(self, acc: _Acc, epoch: int, diverged: dict[int, str]) -> None:
        finite = acc.finite()
        for s, m in enumerate(self.members):
            if m.active and not finite[s]:
                m.active = False
                diverged[s] = f"non-finite actor or critic loss in epoch {epoch}"

    # --- evaluation and metrics ---------------------------------------------------------------

    def _evaluate(self, epoch: int) -> dict[int, tuple[list[float], list[int]]]:
        lp = self.cfg.loop
        if not lp.eval_every or not (epoch % lp.eval_every == 0 or epoch == lp.epochs):
            return {}
        out = {}
        for s, m in enumerate(self.members):
            if not m.active:
                continue
            rets, lens = [], []
            for _ in range(lp.eval_episodes):
                ret, n = self._eval_episode(s)
                rets.append(ret)
                lens.append(n)
            out[s] = (rets, lens)
        return out

    def _eval_episode(self, s: int) -> tuple[float, int]:
        """One episode of the unperturbed, deterministic policy in member s's eval env."""
        env = self.eval_envs[s]
        obs, _ = env.reset()
        mean, std = self.obs_norm.mean_std()
        p = {k: v.detach()[s : s + 1] for k, v in self.agent.actor.items()}
        ret, n, done = 0.0, 0, False
        while not done:
            x = np.clip((obs - mean[s]) / std[s], -self.cfg.ddpg.obs_clip, self.cfg.ddpg.obs_clip)
            with torch.inference_mode():
                a = actor(p, torch.from_numpy(x.astype(np.float32)).view(1, 1, -1)).view(-1).numpy()
            obs, r, term, trunc, _ = env.step(self.centre + self.half * a)
            ret += float(r)
            n += 1
            done = bool(term or trunc)
        return ret, n

    def _metrics(
        self,
        s: int,
        acc: _Acc,
        rets: list[float],
        lens: list[int],
        actions: list[np.ndarray],
        duration: float,
        updates: int,
    ) -> dict[str, float]:
        m = self.members[s]
        nan = math.nan
        acts = np.stack(actions) if actions else np.zeros((1, self.act_dim))
        out = {
            "rollout/return_history": float(np.mean(m.history)) if m.history else nan,
            "rollout/return": float(np.mean(rets)) if rets else nan,
            "rollout/return_all": m.all_returns_sum / m.episodes if m.episodes else nan,
            "rollout/episodes": float(m.episodes),
            "rollout/episode_steps": float(np.mean(lens)) if lens else nan,
            "rollout/actions_mean": float(acts.mean()),
            "rollout/actions_std": float(acts.std()),
            "noise/param_stddev": float(self.noise.sigma[s]),
            "perf/env_steps_per_s": len(actions) / duration if duration > 0 else nan,
            "perf/updates_per_s": updates / duration if duration > 0 else nan,
            "total/steps": float(m.total_steps),
            "total/episodes": float(m.episodes),
            "total/duration": m.duration,
        }
        out.update(acc.means(s))
        return out

    # --- persistence --------------------------------------------------------------------------

    def _member_state(self, s: int) -> dict[str, Any]:
        m = self.members[s]
        return {
            "config": self.cfgs[s].canonical_json(),
            "epoch": self.epoch,
            "cycles_done": self.cycles_done,
            "train_steps": self.train_steps,
            "calibrated": self.calibrated,
            "agent": self.agent.member_state(s),
            "pert": {k: v[s].clone() for k, v in self.pert.items()},
            "obs_norm": self.obs_norm.state_dict(s),
            "sigma": float(self.noise.sigma[s]),
            "torch_gen": self.gens[s].get_state(),
            "np_rng": self.rngs[s].bit_generator.state,
            "env": get_env_state(self.envs[s]),
            "eval_env": get_env_state(self.eval_envs[s]) if self.eval_envs else None,
            "runtime": {**vars(m), "history": list(m.history)},
            "replay_saved": self.replay_saved[s],
        }

    def _resume(self, workdirs: list[Path]) -> None:
        states = [ckpt.load_member(w) for w in workdirs]
        epochs = {st["epoch"] for st in states}
        if len(epochs) != 1:
            raise PackError(f"pack members checkpointed at different epochs {sorted(epochs)}")
        for s, (st, c) in enumerate(zip(states, self.cfgs, strict=True)):
            if st["config"] != c.canonical_json():
                raise ckpt.CheckpointError(f"checkpoint in {workdirs[s]} belongs to another config")
        first = states[0]
        self.epoch, self.cycles_done = first["epoch"], first["cycles_done"]
        self.train_steps, self.calibrated = first["train_steps"], first["calibrated"]
        self.agent.load_member_states([st["agent"] for st in states])
        with torch.no_grad():
            for k, v in self.pert.items():
                v.copy_(torch.stack([st["pert"][k] for st in states]))
        for s, st in enumerate(states):
            self.obs_norm.load_state_dict(s, st["obs_norm"])
            self.noise.sigma[s] = st["sigma"]
            self.gens[s].set_state(st["torch_gen"])
            self.rngs[s].bit_generator.state = st["np_rng"]
            set_env_state(self.envs[s], st["env"])
            if self.eval_envs:
                set_env_state(self.eval_envs[s], st["eval_env"])
            rt = dict(st["runtime"])
            rt["history"] = deque(rt["history"], maxlen=100)
            self.members[s] = MemberRuntime(**rt)
            ckpt.load_replay(workdirs[s], self.replay, s, st["replay_saved"])
            self.replay_saved[s] = st["replay_saved"]


class _Acc:
    """Sums of per-step (S,) statistics, kept as tensors until the epoch ends (no syncs)."""

    def __init__(self, members: int) -> None:
        self.members = members
        self.sums: dict[str, Tensor] = {}
        self.counts: dict[str, int] = {}
        self.ok: Tensor | None = None
        self.noise: list[np.ndarray] = []

    def add(self, stats: dict[str, Tensor]) -> None:
        for k, v in stats.items():
            if k == "health":  # 0 while the losses are finite, NaN once any step's was not
                self.ok = v if self.ok is None else self.ok + v
            elif k in self.sums:
                self.sums[k] = self.sums[k] + v
                self.counts[k] += 1
            else:
                self.sums[k], self.counts[k] = v, 1

    def add_noise(self, d: np.ndarray) -> None:
        self.noise.append(d)

    def finite(self) -> np.ndarray:
        return np.ones(self.members, bool) if self.ok is None else torch.isfinite(self.ok).numpy()

    def means(self, s: int) -> dict[str, float]:
        out = {k: float(v[s]) / self.counts[k] for k, v in self.sums.items()}
        if self.noise:
            out["noise/distance"] = float(np.mean([d[s] for d in self.noise]))
        return out


def train_pack(
    cfgs: list[RunConfig],
    sink: MetricSink,
    workdirs: list[Path] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> PackResult:
    """Train (or resume, where every workdir holds a checkpoint) a pack of members."""
    return PackTrainer(cfgs, sink, workdirs).run(should_stop)
