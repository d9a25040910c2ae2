"""The epoch loop (baselines ``training.train``) for a pack of members trained in lockstep.

epoch = cycles x (rollout_steps env steps for every member, then train_steps updates);
the first ``warmup_cycles`` cycles only collect data. Every member has its own env, replay
slice, observation statistics, noise scale, RNGs and optimiser state; a pack of S gives each
member the curve it gets alone. Members may differ in what only the aux step reads (a mixed pack:
one shared main step, one aux step per arm, :mod:`roboaux_lab.agent.pack`; ``arms.py`` orders
them). A member whose losses turn non-finite is frozen and reported as
diverged; the rest go on. At the end of each epoch every active member's metrics go to the sink
and then its checkpoint is written, so a resumed member replays at most one epoch (and
overwrites its metrics with identical values).

Beside the loop: ``batch.py`` draws the update batches, ``metrics.py`` turns an epoch into the
sink's numbers, ``resume.py`` says what a checkpoint holds (``checkpoint.py`` writes the files).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from roboaux_lab.agent.ddpg import PackAgent
from roboaux_lab.agent.envs import action_scaler, env_dims, make_env
from roboaux_lab.agent.networks import actor
from roboaux_lab.agent.obs_norm import PackObsNorm
from roboaux_lab.agent.precision import check as check_matmul
from roboaux_lab.agent.precision import check_shapes, matmul_precision
from roboaux_lab.agent.replay import PackReplay
from roboaux_lab.config import RunConfig
from roboaux_lab.train import checkpoint as ckpt
from roboaux_lab.train.arms import CallerSink, arm_order, check_pack, to_caller
from roboaux_lab.train.batch import CycleBatches
from roboaux_lab.train.explore import Acting
from roboaux_lab.train.metrics import CycleStats, MemberRuntime, epoch_metrics
from roboaux_lab.train.resume import restore, save_checkpoints
from roboaux_lab.train.sink import MetricSink

EVAL_SEED_OFFSET = 1_000_003  # eval episodes never share the training env's reset seeds


@dataclass
class PackResult:
    states: list[str]
    """Per member: succeeded, diverged or interrupted."""
    last_epoch: list[int]


class PackTrainer:
    def __init__(self, cfgs: list[RunConfig], sink: MetricSink, workdirs: list[Path] | None = None) -> None:
        """Members may differ in what only the aux step reads (``config.pack_key``); the trainer
        holds each arm's members contiguous: its member s is the caller's ``order[s]`` (the sink,
        ``workdirs`` and the result speak of the caller's)."""
        check_pack(cfgs)
        check_matmul(cfgs[0].net.matmul)  # a main-step field: every member's (check_pack)
        self.order = arm_order(cfgs)
        cfgs = [cfgs[i] for i in self.order]
        if workdirs is not None:
            workdirs = [workdirs[i] for i in self.order]
        if self.order != sorted(self.order):
            sink = CallerSink(sink, self.order)
        self.cfgs, self.cfg, self.sink = cfgs, cfgs[0], sink
        # Adam's second moments and tiny gradients drift into denormal floats, which x86 runs
        # ~100x slower: without this an epoch got 60% slower by epoch 4. Deterministic still.
        torch.set_flush_denormal(True)
        self.workdirs = workdirs
        cfg, n = self.cfg, len(cfgs)
        self.envs = [make_env(cfg.env.id, cfg.env.kwargs) for _ in cfgs]
        self.eval_envs = [make_env(cfg.env.id, cfg.env.kwargs) for _ in cfgs] if cfg.loop.eval_every else []
        self.obs_dim, self.act_dim = env_dims(self.envs[0])
        check_shapes(cfg, self.obs_dim, self.act_dim)
        self.centre, self.half = action_scaler(self.envs[0])
        self.gens = [torch.Generator().manual_seed(c.seed) for c in cfgs]
        self.rngs = [np.random.default_rng(c.seed) for c in cfgs]
        self.agent = PackAgent(cfgs, self.obs_dim, self.act_dim, self.gens)
        self.replay = PackReplay(n, cfg.ddpg.replay_size, self.obs_dim, self.act_dim)
        self.obs_norm = PackObsNorm(n, self.obs_dim, cfg.ddpg.obs_var_floor, cfg.ddpg.obs_clip)
        self.acting = Acting(cfg, self.agent.actor, self.gens, self.act_dim)
        self.noise, self.pert = self.acting.noise, self.acting.pert  # what a checkpoint holds
        self.epoch = 0  # epochs finished
        self.cycles_done = 0
        self.train_steps = 0
        self.calibrated = False
        self.replay_saved = [{"count": 0, "final_count": 0, "rows": 0, "final_rows": 0} for _ in cfgs]
        self.members = [MemberRuntime(obs=np.zeros(self.obs_dim, np.float32)) for _ in cfgs]
        if workdirs is not None and all(ckpt.has_checkpoint(w) for w in workdirs):
            restore(self, workdirs)
        else:
            for s, (env, c) in enumerate(zip(self.envs, cfgs, strict=True)):
                obs, _ = env.reset(seed=c.seed)
                self.members[s].obs = obs.astype(np.float32)
                self.acting.episode_start(s)
            for env, c in zip(self.eval_envs, cfgs, strict=False):
                env.reset(seed=c.seed + EVAL_SEED_OFFSET)

    def gradients_of(self, member: int) -> str:
        """Which gradient path computes each step of the caller's ``member`` (the job log's)."""
        return self.agent.gradients_of(self.order.index(member))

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
        return PackResult(to_caller(self.order, states), [self.epoch] * len(self.cfgs))

    def _epoch(self) -> None:
        # net.matmul for every product of the epoch's updates, calibration and noise adaptation
        # (acting is NumPy, evaluation fp32); the process's own setting is back after it (tests
        # and `roboaux train` train in-process)
        with matmul_precision(self.cfg.net.matmul):
            self._train_epoch()

    def _train_epoch(self) -> None:
        lp, epoch = self.cfg.loop, self.epoch + 1
        t0 = time.perf_counter()
        acc = CycleStats(len(self.members))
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
            acc = CycleStats(len(self.members))  # train/*, aux/*, grads/*: the last cycle's means, as coded
            updates += self._train_cycle(acc, grads=last, diagnose=last and lp.diag_every_epoch)
            self._check_divergence(acc, epoch, diverged)
        duration = time.perf_counter() - t0
        evals = self._evaluate(epoch)
        for s, m in enumerate(self.members):
            if not m.active and s not in diverged:
                continue
            m.duration += duration
            metrics = epoch_metrics(
                m,
                acc,
                s,
                returns=ep_returns[s],
                lengths=ep_lengths[s],
                actions=actions[s],
                act_dim=self.act_dim,
                noise=self.acting.metrics(s),
                duration=duration,
                updates=updates,
            )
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
            save_checkpoints(self, self.workdirs, epoch)

    # --- acting -------------------------------------------------------------------------------

    def _act(self, obs: np.ndarray | None = None) -> np.ndarray:
        """Every member's action for its observation (S, D) float32 (default: each m.obs)."""
        mean, std = self.obs_norm.mean_std()
        if obs is None:
            obs = np.stack([m.obs for m in self.members])
        return self.acting.act(obs, mean, std, warmup=self.cycles_done < self.cfg.loop.warmup_cycles)

    def _rollout(
        self, ep_returns: list[list[float]], ep_lengths: list[list[int]], actions: list[list[np.ndarray]]
    ) -> None:
        n = len(self.members)
        everyone = np.arange(n)
        obs = np.stack([m.obs for m in self.members])  # s_t of every member, float32
        for _ in range(self.cfg.loop.rollout_steps):
            acts = self._act(obs)
            # this step's transitions, a row per member; row s of cur is s's next s_t
            nxt, cur = np.empty_like(obs), obs.copy()
            rew, ep = np.empty(n, np.float32), np.empty(n, np.int64)
            term_, trunc_ = np.zeros(n, np.bool_), np.zeros(n, np.bool_)
            idx: list[int] = []
            for s, m in enumerate(self.members):
                if not m.active:
                    continue
                a = acts[s]
                obs1, r, term, trunc, _ = self.envs[s].step(self.centre + self.half * a)
                nxt[s] = obs1  # the float32 cast on assignment, as astype(np.float32)
                cur[s] = nxt[s]
                r = float(r)
                idx.append(s)
                rew[s], term_[s], trunc_[s], ep[s] = r, term, trunc, m.episode
                actions[s].append(a)
                m.ep_return += r
                m.ep_len += 1
                m.total_steps += 1
                if term or trunc:
                    ep_returns[s].append(m.ep_return)
                    ep_lengths[s].append(m.ep_len)
                    m.history.append(m.ep_return)
                    m.all_returns_sum += m.ep_return
                    m.episodes += 1
                    m.episode += 1
                    m.ep_return, m.ep_len = 0.0, 0
                    cur[s] = self.envs[s].reset()[0]
                    self.acting.episode_start(s)
            if idx:  # the members' transitions stored at once, one array op per field
                if len(idx) == n:  # every member: the rows as they are, no gathers
                    members, o0, a0, o1 = everyone, obs, acts, nxt
                    fields = (rew, term_, trunc_, ep)
                else:
                    members = np.array(idx)
                    o0, a0, o1 = obs[members], acts[members], nxt[members]
                    fields = (rew[members], term_[members], trunc_[members], ep[members])
                self.replay.add_many(members, o0, a0, fields[0], o1, *fields[1:])
                self.obs_norm.update_many(members, o0)
            obs = cur
        for s, m in enumerate(self.members):
            if m.active:
                m.obs = obs[s].copy()

    # --- training -----------------------------------------------------------------------------

    def _train_cycle(self, acc: CycleStats, grads: bool, diagnose: bool) -> int:
        cfg = self.cfg
        norm = self.obs_norm.normaliser() if cfg.ddpg.obs_norm else None
        batches = CycleBatches(cfg, self.replay, self.rngs, self.agent.pairs, norm)
        active = np.array([m.active for m in self.members])
        if not self.calibrated:  # each arm's members' own batch, drawn where it is drawn alone
            for c in self.agent.calibrations():
                c.measure(batches.train(c.samples, slice(c.start, c.stop)))
        self.calibrated = True
        n = cfg.loop.train_steps
        for i in range(n):
            if self.acting.adapts(self.train_steps):
                obs = batches.observations(cfg.ddpg.batch_size)
                with torch.no_grad():
                    acc.add_noise(self.noise.adapt(self.agent.actor, obs, self.gens, active))
            stats = self.agent.update(
                batches.train(cfg.ddpg.batch_size), record=grads, diagnose=diagnose and i == n - 1
            )
            acc.add(stats)
            self.train_steps += 1
        return n

    def _check_divergence(self, acc: CycleStats, epoch: int, diverged: dict[int, str]) -> None:
        finite = acc.finite()
        for s, m in enumerate(self.members):
            if m.active and not finite[s]:
                m.active = False
                diverged[s] = f"non-finite actor or critic loss in epoch {epoch}"

    # --- evaluation ---------------------------------------------------------------------------

    def _evaluate(self, epoch: int) -> dict[int, tuple[list[float], list[int]]]:
        lp = self.cfg.loop
        if not lp.eval_every or not (epoch % lp.eval_every == 0 or epoch == lp.epochs):
            return {}
        active = [s for s, m in enumerate(self.members) if m.active]
        if not active:
            return {}
        # float32 under net.matmul = bf16 too: one row per member, so torch's size rule would give
        # a member other bits in a pack than alone (agent/precision.py), and nothing to gain
        with matmul_precision("fp32"):
            return self._eval_episode(active, lp.eval_episodes)

    def _eval_episode(self, members: list[int], episodes: int) -> dict[int, tuple[list[float], list[int]]]:
        """``episodes`` episodes of the unperturbed, deterministic policy in each member's eval env,
        back to back, the members in lockstep: one actor forward per step for the members still
        running. Its rows are independent (a member's actions are the ones it computes alone, as
        in the batched training forward); the statistics are read once, they do not move here."""
        mean, std = self.obs_norm.mean_std()
        envs, centre, half = self.eval_envs, self.centre, self.half
        out: dict[int, tuple[list[float], list[int]]] = {s: ([], []) for s in members}
        running, p = list(members) if episodes > 0 else [], None
        obs = {s: envs[s].reset()[0] for s in running}
        ret, n = dict.fromkeys(members, 0.0), dict.fromkeys(members, 0)
        with torch.inference_mode():
            while running:
                if p is None:  # the running members' rows (all of them: the pack's own views)
                    rows = running if running != list(range(len(self.members))) else None
                    p = {
                        k: v.detach() if rows is None else v.detach()[rows]
                        for k, v in self.agent.actor.items()
                    }
                    m_, s_ = mean[running], std[running]
                x = self.acting.observe(np.stack([obs[s] for s in running]), m_, s_)
                acts = actor(p, torch.from_numpy(x).unsqueeze(1)).squeeze(1).numpy()
                done_members = []
                for a, s in zip(acts, running, strict=True):
                    obs[s], r, term, trunc, _ = envs[s].step(centre + half * a)
                    ret[s] += float(r)
                    n[s] += 1
                    if term or trunc:
                        out[s][0].append(ret[s])
                        out[s][1].append(n[s])
                        ret[s], n[s] = 0.0, 0
                        if len(out[s][0]) == episodes:
                            done_members.append(s)
                        else:
                            obs[s] = envs[s].reset()[0]
                if done_members:
                    running, p = [s for s in running if s not in done_members], None
        return out


def train_pack(
    cfgs: list[RunConfig],
    sink: MetricSink,
    workdirs: list[Path] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> PackResult:
    """Train (or resume, where every workdir holds a checkpoint) a pack of members."""
    try:
        return PackTrainer(cfgs, sink, workdirs).run(should_stop)
    finally:
        # flush-to-zero is process-wide: a caller that trains in-process (tests, `roboaux train`)
        # gets its own float arithmetic back unchanged
        torch.set_flush_denormal(False)
