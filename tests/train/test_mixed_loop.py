"""Mixed packs in the epoch loop: every member's curve is its solo curve bit for bit, on every
gradient path, for the arms of figures 4, 5 and 8; resume across pack compositions; divergence;
the one-line error for members that cannot share a main step."""

from __future__ import annotations

import math
import os
from pathlib import Path

import pytest
import torch
from curve_helpers import Curve, assert_same, curves
from lab_fixtures import tiny as tiny_1m

from roboaux_lab.agent import kernels
from roboaux_lab.config import RunConfig, pack_key
from roboaux_lab.train import checkpoint as ckpt
from roboaux_lab.train.errors import PackError
from roboaux_lab.train.loop import PackTrainer, train_pack
from roboaux_lab.train.sink import MemorySink

FIG5 = [[], ["tc"], ["prop"], ["caus"], ["repeat"], ["predict"]]
_SOLO: dict[tuple[str, str], Curve] = {}


def tiny(profile: str = "thesis", **overrides: object) -> RunConfig:
    """lab_fixtures.tiny with a replay of 2000: a pack's first touch of 1e6-row buffers (a huge
    page per member and array) costs more than its training at these sizes."""
    return tiny_1m(profile, ddpg__replay_size=2000, **overrides)


def solo(cfg: RunConfig) -> Curve:
    """The member's curve alone (kept per config and kernel switch: several tests ask again)."""
    key = (cfg.canonical_json(), os.environ.get(kernels.ENV_SWITCH) or "c")  # unset: the C kernels
    if key not in _SOLO:
        sink = MemorySink()
        train_pack([cfg], sink)
        _SOLO[key] = curves(sink, 0)
    return _SOLO[key]


def assert_solo_curves(cfgs: list[RunConfig]) -> MemorySink:
    pack = MemorySink()
    train_pack(cfgs, pack)
    for s, c in enumerate(cfgs):
        assert_same(curves(pack, s), solo(c), f"member {s} ({c.aux.losses}, {c.norm.name}, seed {c.seed})")
    return pack


def figure5(backprop: str, profile: str = "thesis") -> list[RunConfig]:
    """Every arm x 2 seeds, seed-major: the trainer regroups the arms (and maps the members back)."""
    return [tiny(profile, seed=s, aux__losses=a, ddpg__backprop=backprop) for s in (0, 1) for a in FIG5]


def test_a_mixed_pack_of_figure5_arms_gives_each_member_its_solo_curve(gradient_path: str) -> None:
    cfgs = figure5(gradient_path)
    pack = assert_solo_curves(cfgs)
    for s, c in enumerate(cfgs):  # each member's own keys only: no other arm's aux terms
        keys = {k for _, m in curves(pack, s) for k in m}
        assert any(k.startswith("aux/") for k in keys) == bool(c.aux.losses), s
    assert sorted(e[0] for e in pack.episodes) == list(range(len(cfgs)))  # the caller's indices


FAST_PATHS = [("manual", "c")]  # the default run: every path runs figure 5 above
SLOW_PATHS = [("manual", "torch"), ("autograd", "c"), ("autograd", "torch")]


def _cases(*figures: str) -> list[object]:
    """Each figure on the default path in the default run, on the other three marked slow."""
    fast = [pytest.param(p, f, id=f"{p[0]}-{p[1]}-{f}") for p in FAST_PATHS for f in figures]
    slow = [
        pytest.param(p, f, id=f"{p[0]}-{p[1]}-{f}", marks=pytest.mark.slow)
        for p in SLOW_PATHS
        for f in figures
    ]
    return fast + slow


def figure8(backprop: str) -> list[list[RunConfig]]:
    """The four normalisers x (caus, no aux), packed by pack_key (continuous also with its raw
    main losses, which leaves the main step alone); configs that are one job train once."""
    cfgs: dict[str, RunConfig] = {}
    for name in ("none", "clip", "initial", "continuous"):
        for losses in (["caus"], []):
            c = tiny(norm__name=name, aux__losses=losses, ddpg__backprop=backprop)
            cfgs.setdefault(c.config_hash(), c)
    raw = tiny(aux__losses=["caus"], norm__main_losses=False, ddpg__backprop=backprop)
    cfgs.setdefault(raw.config_hash(), raw)
    packs: dict[str, list[RunConfig]] = {}
    for c in cfgs.values():
        packs.setdefault(pack_key(c), []).append(c)
    return list(packs.values())


@pytest.mark.parametrize(
    ("gradient_path", "figure"), _cases("figure8", "figure4", "code-figure5"), indirect=["gradient_path"]
)
def test_mixed_packs_of_figure4_figure8_and_the_code_profile(gradient_path: str, figure: str) -> None:
    if figure == "figure8":
        packs = figure8(gradient_path)
        assert sorted(len(p) for p in packs) == [2, 2, 4]  # none+initial+raw continuous; clip; continuous
        for cfgs in packs:
            assert_solo_curves(cfgs)
    elif figure == "figure4":
        arms = [{"aux__losses": []}] + [
            {"aux__losses": ["caus"], "aux__apply_to": o} for o in ("actor", "critic", "both")
        ]
        assert_solo_curves([tiny(seed=s, ddpg__backprop=gradient_path, **a) for s in (0, 1) for a in arms])
    else:
        assert_solo_curves(figure5(gradient_path, "code"))


def _pack_after_interrupt(cfgs: list[RunConfig], dirs: list[Path]) -> MemorySink:
    """Epoch 1 with checkpoints, then the rest in a new trainer from them: one sink of both."""
    sink = MemorySink()
    first = PackTrainer(cfgs, sink, dirs)
    first.run(should_stop=lambda: first.epoch == 1)
    second = PackTrainer(cfgs, sink, dirs)
    assert second.epoch == 1
    second.run()
    return sink


@pytest.mark.parametrize(("gradient_path", "figure"), _cases("resume"), indirect=["gradient_path"])
def test_a_resumed_mixed_pack_equals_an_uninterrupted_one(
    gradient_path: str, figure: str, tmp_path: Path
) -> None:
    cfgs = [tiny(seed=s, aux__losses=a, loop__epochs=3, ddpg__backprop=gradient_path)
            for s in (0, 1) for a in ([], ["caus", "predict"], ["tc"])]  # fmt: skip
    dirs = [tmp_path / f"m{i}" for i in range(len(cfgs))]
    sink = _pack_after_interrupt(cfgs, dirs)
    for s, (c, d) in enumerate(zip(cfgs, dirs, strict=True)):
        assert ckpt.load_member(d)["config"] == c.canonical_json()  # a workdir follows its member
        assert_same(curves(sink, s), solo(c), f"member {s}")


def test_a_checkpoint_resumes_in_a_pack_of_another_composition(tmp_path: Path) -> None:
    caus, plain, tc = (
        tiny(seed=s, aux__losses=a, loop__epochs=3) for s, a in ((0, ["caus"]), (1, []), (2, ["tc"]))
    )
    d = {name: tmp_path / name for name in ("caus", "plain")}
    # caus and plain each alone for one epoch, then on together as one mixed pack
    for c, name in ((caus, "caus"), (plain, "plain")):
        t = PackTrainer([c], MemorySink(), [d[name]])
        t.run(should_stop=lambda t=t: t.epoch == 1)
    rest = MemorySink()
    PackTrainer([caus, plain], rest, [d["caus"], d["plain"]]).run()
    for s, c in enumerate((caus, plain)):
        assert_same(curves(rest, s), solo(c)[1:], f"alone -> mixed, member {s}")
    # and the reverse: a mixed pack's checkpoints go on alone
    mixed = [tiny(seed=4, aux__losses=["caus"], loop__epochs=3), tc]
    dirs = [tmp_path / "m0", tmp_path / "m1"]
    t = PackTrainer(mixed, MemorySink(), dirs)
    t.run(should_stop=lambda: t.epoch == 2)
    for c, w in zip(mixed, dirs, strict=True):
        alone = MemorySink()
        PackTrainer([c], alone, [w]).run()
        assert_same(curves(alone, 0), solo(c)[2:], f"mixed -> alone, {c.aux.losses}")


def test_a_member_that_diverges_in_a_mixed_pack_leaves_the_others_unchanged() -> None:
    cfgs = [tiny(seed=s, aux__losses=a) for s, a in ((0, ["caus"]), (0, []), (1, ["tc"]), (1, ["caus"]))]
    sink = MemorySink()
    trainer = PackTrainer(cfgs, sink)
    assert trainer.order == [0, 3, 1, 2]  # arms contiguous: caus, no aux, tc
    with torch.no_grad():  # the caller's member 3 (caus, seed 1), where the trainer holds it
        trainer.agent.nets.critic.head.flat[trainer.order.index(3)] = float("nan")
    result = trainer.run()
    assert result.states == ["succeeded"] * 3 + ["diverged"]
    assert sink.ended[0][:3] == (3, "diverged", 1)
    assert math.isnan(sink.curve(3, "train/loss_critic")[0])
    assert [ep for mem, ep, _ in sink.epochs if mem == 3] == [1]
    for s in (0, 1, 2):  # member 0 shares the diverged member's aux group
        assert_same(curves(sink, s), solo(cfgs[s]), f"member {s}")


def test_members_that_cannot_share_a_main_step_are_refused_in_one_line() -> None:
    cases = [
        ({"ddpg__critic_lr": 1e-4}, r"ddpg\.critic_lr \(0\.0001 vs 0\.001\)"),
        ({"norm__name": "clip", "aux__losses": ["caus"]}, r"norm\.name \('clip' vs 'continuous'\)"),
        ({"fidelity__legacy_dup_l2": True}, r"fidelity\.legacy_dup_l2 \(True vs False\)"),
    ]
    for overrides, field in cases:
        with pytest.raises(PackError, match=f"member 1 differs from member 0 in {field}") as err:
            PackTrainer([tiny(seed=0, aux__losses=["tc"]), tiny(seed=1, **overrides)], MemorySink())
        assert "\n" not in str(err.value)
