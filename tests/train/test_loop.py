"""The epoch loop: determinism, packs, resume, divergence, metric keys."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from curve_helpers import assert_pack_equals_solo, assert_same, curves
from lab_fixtures import tiny

from roboaux_lab.config import RunConfig
from roboaux_lab.train import checkpoint as ckpt
from roboaux_lab.train.errors import PackError
from roboaux_lab.train.loop import PackTrainer, train_pack
from roboaux_lab.train.sink import MemorySink

ALL_AUX = ["tc", "prop", "caus", "repeat", "predict"]
ROBOTIC = ["tc", "prop", "caus", "repeat"]


def test_same_config_and_seed_give_identical_metrics(gradient_path: str) -> None:
    cfg = tiny(aux__losses=["caus", "tc"], ddpg__backprop=gradient_path)
    a, b = MemorySink(), MemorySink()
    train_pack([cfg], a)
    train_pack([cfg], b)
    assert_same(curves(a, 0), curves(b, 0))
    assert len(curves(a, 0)) == cfg.loop.epochs


def test_another_seed_gives_another_curve() -> None:
    a, b = MemorySink(), MemorySink()
    train_pack([tiny(seed=0)], a)
    train_pack([tiny(seed=1)], b)
    assert a.curve(0, "train/loss_critic") != b.curve(0, "train/loss_critic")


# Each gradient path; on the manual ones ROBOTIC is the hand-written aux step, ALL_AUX its autograd
# fallback (predict). The autograd path runs one aux step for both, so it skips ROBOTIC (time).
PACK_CASES = [
    *[(path, profile, losses) for path in [("manual", "c"), ("manual", "torch")]
      for profile, losses in [("thesis", ALL_AUX), ("code", ALL_AUX), ("thesis", ROBOTIC)]],
    (("autograd", "c"), "thesis", ALL_AUX),
    (("autograd", "c"), "code", ALL_AUX),
    (("autograd", "torch"), "thesis", ALL_AUX),
]  # fmt: skip


@pytest.mark.parametrize(
    ("gradient_path", "profile", "losses"),
    PACK_CASES,
    indirect=["gradient_path"],
    ids=[f"{b}-{k}-{p}-{'all' if ls == ALL_AUX else 'robotic'}" for (b, k), p, ls in PACK_CASES],
)
def test_a_pack_gives_each_member_its_solo_curve_bit_for_bit(
    gradient_path: str, profile: str, losses: list[str]
) -> None:
    assert_pack_equals_solo(
        [tiny(profile, seed=s, aux__losses=losses, ddpg__backprop=gradient_path) for s in (3, 1, 2)]
    )


def test_pack_members_must_agree_on_the_main_step() -> None:
    with pytest.raises(PackError, match=r"member 1 differs from member 0 in ddpg\.tau \(0\.01 vs 0\.001\)"):
        PackTrainer([tiny(seed=0), tiny(seed=1, ddpg__tau=0.01)], MemorySink())


def _resume_matches(cfg: RunConfig, tmp_path: Path, stop_after: int = 1) -> None:
    full = MemorySink()
    train_pack([cfg], full)
    part = MemorySink()
    first = PackTrainer([cfg], part, [tmp_path])
    first.run(should_stop=lambda: first.epoch == stop_after)
    assert [ep for _, ep, _ in part.epochs] == list(range(1, stop_after + 1))
    assert part.checkpoints and part.checkpoints[-1][1] == stop_after
    rest = MemorySink()
    trainer = PackTrainer([cfg], rest, [tmp_path])
    assert trainer.epoch == stop_after
    trainer.run()
    assert_same(curves(part, 0) + curves(rest, 0), curves(full, 0))


def test_resume_equals_uninterrupted(tmp_path: Path, gradient_path: str) -> None:
    _resume_matches(tiny(aux__losses=ALL_AUX, loop__epochs=3, ddpg__backprop=gradient_path), tmp_path)


@pytest.mark.mujoco
def test_resume_equals_uninterrupted_mid_episode_on_mujoco(tmp_path: Path) -> None:
    # Hopper terminates at random times: the checkpoint falls mid-episode, so the simulator
    # state itself must come back bit for bit.
    cfg = tiny(env__id="Hopper-v5", aux__losses=["caus"], loop__epochs=3, loop__rollout_steps=150)
    _resume_matches(cfg, tmp_path)


def test_resume_cuts_replay_rows_of_an_epoch_that_crashed(tmp_path: Path) -> None:
    cfg = tiny(loop__epochs=3)
    PackTrainer([cfg], MemorySink(), [tmp_path]).run(should_stop=lambda: True)
    obs_file = tmp_path / "replay" / "obs.bin"
    good = obs_file.stat().st_size
    with obs_file.open("ab") as fh:  # rows appended, then a crash before ckpt.pt was replaced
        fh.write(b"\0" * 4 * 3 * 50)
    trainer = PackTrainer([cfg], MemorySink(), [tmp_path])
    assert obs_file.stat().st_size == good
    assert int(trainer.replay.count[0]) == 400


def test_a_diverged_member_is_frozen_and_the_others_go_on() -> None:
    cfgs = [tiny(seed=0), tiny(seed=1)]
    sink = MemorySink()
    trainer = PackTrainer(cfgs, sink)
    with torch.no_grad():
        trainer.agent.nets.critic.head.flat[1] = float("nan")  # member 1 only
    result = trainer.run()
    assert result.states == ["succeeded", "diverged"]
    assert sink.ended[0][:3] == (1, "diverged", 1)
    assert math.isnan(sink.curve(1, "train/loss_critic")[0])  # the diverged epoch is still logged
    assert [ep for mem, ep, _ in sink.epochs if mem == 1] == [1]
    solo = MemorySink()
    train_pack([cfgs[0]], solo)
    assert_same(curves(sink, 0), curves(solo, 0))


def test_epoch_metrics_hold_the_documented_keys() -> None:
    sink = MemorySink()
    train_pack([tiny(aux__losses=["caus", "predict"], loop__train_steps=50)], sink)
    _, epoch, metrics = sink.epochs[-1]
    required = {
        "rollout/return_history",
        "rollout/return",
        "rollout/episodes",
        "eval/return",
        "train/loss_actor",
        "train/loss_critic",
        "grads/actor",
        "grads/critic",
        "grads/aux",
        "grads/actor_l2",
        "grads/critic_l2",
        "grads/aux_l2",
        "noise/param_stddev",
        "noise/distance",
        "perf/env_steps_per_s",
        "perf/updates_per_s",
        "aux/actor/caus",
        "aux/critic/caus",
        "aux/critic/predict",
        "grads/aux/critic/caus_l2",
        "grads/aux/critic/caus_cos",
        "grads/aux/actor/predict_l2",
    }
    assert required <= metrics.keys()
    assert metrics["total/steps"] == 2 * 4 * 100
    assert metrics["rollout/episodes"] == 4  # Pendulum: 200-step episodes
    assert -1.0 <= metrics["grads/aux/critic/caus_cos"] <= 1.0
    assert sink.episodes[-1][:3] == (0, epoch, "eval")
    assert sink.episodes[-1][4] == [200]


def test_each_checkpoint_appends_only_its_epochs_rows(tmp_path: Path) -> None:
    cfg = tiny(loop__epochs=3)
    sizes = []

    class Watch(MemorySink):
        def checkpointed(self, member: int, epoch: int, path: Path) -> None:
            super().checkpointed(member, epoch, path)
            sizes.append((tmp_path / "replay" / "obs.bin").stat().st_size // (4 * 3))

    trainer = PackTrainer([cfg], Watch(), [tmp_path])
    trainer.run(should_stop=lambda: trainer.epoch == 2)
    assert sizes == [400, 800]  # rows on disk = rows stored, not 400 + 800
    rest = MemorySink()
    PackTrainer([cfg], rest, [tmp_path]).run()
    full = MemorySink()
    train_pack([cfg], full)
    assert_same(curves(rest, 0), curves(full, 0)[2:])
    assert (tmp_path / "replay" / "obs.bin").stat().st_size // 12 == 1200


def test_resume_after_the_ring_wrapped(tmp_path: Path) -> None:
    cfg = tiny(loop__epochs=3, ddpg__replay_size=500)  # 400 rows per epoch: wraps in epoch 2
    _resume_matches(cfg, tmp_path, stop_after=2)


@pytest.mark.parametrize("norm", ["none", "clip", "initial", "continuous"])
@pytest.mark.parametrize("losses", [[], ["caus"]])
def test_every_normaliser_trains_with_and_without_aux(norm: str, losses: list[str]) -> None:
    # figure 8's grid: each normaliser, each with and without the aux loss
    sink = MemorySink()
    assert train_pack([tiny(norm__name=norm, aux__losses=losses, loop__epochs=1)], sink).states == [
        "succeeded"
    ]
    assert math.isfinite(sink.epochs[-1][2]["train/loss_critic"])


def test_a_crash_while_the_replay_is_rewritten_leaves_the_last_checkpoint_whole(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # 400 rows per epoch, a ring of 300: every checkpoint rewrites the replay files whole
    cfg = tiny(loop__epochs=3, ddpg__replay_size=300)
    first = PackTrainer([cfg], MemorySink(), [tmp_path])
    first.run(should_stop=lambda: first.epoch == 1)

    def disk_full(*args: object, **kwargs: object) -> None:
        raise OSError("disk full")

    crashed = PackTrainer([cfg], MemorySink(), [tmp_path])  # resumes after epoch 1
    with monkeypatch.context() as m:
        m.setattr(ckpt.torch, "save", disk_full)  # epoch 2's replay is written, its ckpt.pt is not
        with pytest.raises(OSError, match="disk full"):
            crashed.run()
    rest = MemorySink()
    PackTrainer([cfg], rest, [tmp_path]).run()  # resumes after epoch 1 again, from intact files
    full = MemorySink()
    train_pack([cfg], full)
    assert_same(curves(rest, 0), curves(full, 0)[1:])


def test_huge_finite_losses_are_not_divergence_but_a_non_finite_one_is() -> None:
    from roboaux_lab.agent.diagnostics import health
    from roboaux_lab.train.metrics import CycleStats

    big = torch.tensor([3e38, 1.0, 3e38])  # float32: 3e38 + 3e38 overflows to inf
    bad = torch.tensor([1.0, float("inf"), float("nan")])
    acc = CycleStats(3)
    for _ in range(50):  # a cycle's train steps
        acc.add([(0, 3, {"health": health(big, big)})])
    assert acc.finite().tolist() == [True, True, True]
    acc.add([(0, 3, {"health": health(big, bad)})])
    assert acc.finite().tolist() == [True, False, False]
    assert not torch.isfinite(health(bad, big)[1:]).any()  # either loss counts
