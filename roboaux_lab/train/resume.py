"""Resume glue: a member's whole training state into its checkpoint and back into a trainer.

``checkpoint.py`` owns the files (atomic ``ckpt.pt``, append-only replay); this module owns
what goes in them. A member's state is everything its next epoch depends on: networks and
optimisers, the acting copy, normaliser, noise scale, RNG and env states, counters and the
episode history, so a resumed member continues bit for bit where it stopped.
"""

from __future__ import annotations

from collections import deque
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from roboaux_lab.agent.envs import get_env_state, set_env_state
from roboaux_lab.train import checkpoint as ckpt
from roboaux_lab.train.errors import PackError
from roboaux_lab.train.metrics import MemberRuntime

if TYPE_CHECKING:
    from roboaux_lab.train.loop import PackTrainer


def member_state(t: PackTrainer, s: int) -> dict[str, Any]:
    """Member s's state after the trainer's last finished epoch (what ``ckpt.pt`` holds)."""
    m = t.members[s]
    return {
        "config": t.cfgs[s].canonical_json(),
        "epoch": t.epoch,
        "cycles_done": t.cycles_done,
        "train_steps": t.train_steps,
        "calibrated": t.calibrated,
        "agent": t.agent.member_state(s),
        "pert": {k: v[s].clone() for k, v in t.pert.items()},
        "obs_norm": t.obs_norm.state_dict(s),
        "sigma": float(t.noise.sigma[s]),
        "torch_gen": t.gens[s].get_state(),
        "np_rng": t.rngs[s].bit_generator.state,
        "env": get_env_state(t.envs[s]),
        "eval_env": get_env_state(t.eval_envs[s]) if t.eval_envs else None,
        "runtime": {**vars(m), "history": list(m.history)},
        "replay_saved": t.replay_saved[s],
    }


def save_checkpoints(t: PackTrainer, workdirs: list[Path], epoch: int) -> None:
    """Checkpoint every active member after ``epoch`` (its metrics are already in the sink)."""
    for s, m in enumerate(t.members):
        if m.active:
            state = member_state(t, s)
            path = ckpt.save_member(workdirs[s], state, t.replay, s)
            t.replay_saved[s] = state["replay_saved"]  # the next epoch appends after these
            t.sink.checkpointed(s, epoch, path)


def restore(t: PackTrainer, workdirs: list[Path]) -> None:
    """Load every member's checkpoint into a freshly built trainer; all must be at one epoch."""
    states = [ckpt.load_member(w) for w in workdirs]
    epochs = {st["epoch"] for st in states}
    if len(epochs) != 1:
        raise PackError(f"pack members checkpointed at different epochs {sorted(epochs)}")
    for s, (st, c) in enumerate(zip(states, t.cfgs, strict=True)):
        if st["config"] != c.canonical_json():
            raise ckpt.CheckpointError(f"checkpoint in {workdirs[s]} belongs to another config")
    first = states[0]
    t.epoch, t.cycles_done = first["epoch"], first["cycles_done"]
    t.train_steps, t.calibrated = first["train_steps"], first["calibrated"]
    t.agent.load_member_states([st["agent"] for st in states])
    with torch.no_grad():
        for k, v in t.pert.items():
            v.copy_(torch.stack([st["pert"][k] for st in states]))
    for s, st in enumerate(states):
        t.obs_norm.load_state_dict(s, st["obs_norm"])
        t.noise.sigma[s] = st["sigma"]
        t.gens[s].set_state(st["torch_gen"])
        t.rngs[s].bit_generator.state = st["np_rng"]
        set_env_state(t.envs[s], st["env"])
        if t.eval_envs:
            set_env_state(t.eval_envs[s], st["eval_env"])
        rt = dict(st["runtime"])
        rt["history"] = deque(rt["history"], maxlen=100)
        t.members[s] = MemberRuntime(**rt)
        ckpt.load_replay(workdirs[s], t.replay, s, st["replay_saved"])
        t.replay_saved[s] = st["replay_saved"]
