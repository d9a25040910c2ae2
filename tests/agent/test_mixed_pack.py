"""A mixed pack's agent: one shared main step, an aux step per arm on row views of the banks, and
each member's update, statistics and saved state bit for bit its solo agent's."""

from __future__ import annotations

from typing import Any

import pytest
import torch
from lab_fixtures import tiny
from torch import Tensor

from roboaux_lab.agent.ddpg import PackAgent, TrainBatch
from roboaux_lab.agent.gradients.manual import ManualPath
from roboaux_lab.agent.groups import RowStats
from roboaux_lab.config import RunConfig

OBS, ACT, B = 5, 2, 16
FIG5 = [[], ["tc"], ["prop"], ["caus"], ["repeat"], ["predict"]]


def batch(members: int, seed: int = 0) -> TrainBatch:
    g = torch.Generator().manual_seed(seed)

    def r(*shape: int, scale: float = 0.3) -> Tensor:
        return torch.randn(*shape, generator=g) * scale

    obs = [r(members, B, OBS) for _ in range(4)]
    return TrainBatch(
        *obs,
        r(members, B, ACT).tanh(),
        r(members, B, ACT).tanh(),
        r(members, B, scale=1.0),
        r(members, B, scale=1.0),
        (torch.rand(members, B, generator=g) > 0.8).float(),
        torch.rand(members, B, generator=g) > 0.3,  # some pairs masked out
        torch.cat(obs, 1),
    )


def pack_of(cfgs: list[RunConfig]) -> PackAgent:
    return PackAgent(cfgs, OBS, ACT, [torch.Generator().manual_seed(c.seed) for c in cfgs])


def member_stats(pieces: list[RowStats], s: int) -> dict[str, Tensor]:
    return {k: v[s - a] for a, b, st in pieces if a <= s < b for k, v in st.items()}


def assert_same_tree(mine: Any, theirs: Any, where: str = "") -> None:
    if isinstance(theirs, dict):
        assert mine.keys() == theirs.keys(), where
        for k in theirs:
            assert_same_tree(mine[k], theirs[k], f"{where}/{k}")
    elif isinstance(theirs, list):
        assert len(mine) == len(theirs), where
        for i, (m, t) in enumerate(zip(mine, theirs, strict=True)):
            assert_same_tree(m, t, f"{where}[{i}]")
    elif torch.is_tensor(theirs):
        assert mine.shape == theirs.shape and mine.dtype == theirs.dtype, where
        assert ((mine == theirs) | (mine.isnan() & theirs.isnan())).all(), where  # bit for bit (NaN too)
    else:
        assert mine == theirs, where


FAMILIES: dict[str, list[RunConfig]] = {
    "figure5": [tiny(seed=s, aux__losses=a) for a in FIG5 for s in (0, 1)],
    # one pack key: the normalisers that leave the main step alone (initial without aux terms is
    # the none job itself), with and without causality
    "figure8-none-key": [
        tiny(seed=0, norm__name=n, aux__losses=a)
        for n, a in [("none", ["caus"]), ("none", []), ("initial", ["caus"])]
    ]
    + [tiny(seed=0, aux__losses=["caus"], norm__main_losses=False)],  # continuous on the aux terms only
    "figure8-clip-key": [tiny(seed=0, norm__name="clip", aux__losses=a) for a in (["caus"], [])],
    "figure4": [tiny(seed=0, aux__losses=[])]
    + [
        tiny(seed=s, aux__losses=["caus"], aux__apply_to=o)
        for o in ("actor", "critic", "both")
        for s in (0, 1)
    ],
    "code-figure5": [tiny("code", seed=s, aux__losses=a) for a in FIG5 for s in (0, 1)],
    # the action at the critic's input: the banks do not stack (autograd only)
    "sb3": [tiny("sb3", seed=s, aux__losses=a) for a in ([], ["caus"], ["tc", "predict"]) for s in (0, 1)],
}


@pytest.mark.parametrize("family", [f for f in FAMILIES if f != "sb3"])
def test_each_members_update_is_its_solo_update(family: str, gradient_path: str) -> None:
    _check_family(family, gradient_path)


@pytest.mark.parametrize("ops", ["c", "torch"])
def test_each_sb3_members_update_is_its_solo_update_on_autograd(
    ops: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The sb3 profile on autograd only: the manual path refuses it (tests/agent/test_sb3_networks.py)."""
    from roboaux_lab.agent import kernels

    monkeypatch.setenv(kernels.ENV_SWITCH, ops)
    kernels.reset()
    try:
        _check_family("sb3", "autograd")
    finally:
        kernels.reset()


def _check_family(family: str, gradient_path: str) -> None:
    from dataclasses import replace

    cfgs = [replace(c, ddpg=replace(c.ddpg, backprop=gradient_path)) for c in FAMILIES[family]]
    pack = pack_of(cfgs)
    solos = [pack_of([c]) for c in cfgs]
    b = batch(len(cfgs))
    for c in pack.calibrations():  # the initial normaliser's constants, per arm
        c.measure(b.rows(c.start, c.stop, True))
    for s, solo in enumerate(solos):
        solo.calibrate(b.rows(s, s + 1, solo.pairs))
    for i, (record, diagnose) in enumerate([(False, False), (True, False), (True, True)]):
        b = batch(len(cfgs), seed=i + 1)
        got = pack.update(b, record, diagnose)
        for s, solo in enumerate(solos):
            want = member_stats(solo.update(b.rows(s, s + 1, solo.pairs), record, diagnose), 0)
            assert_same_tree(member_stats(got, s), want, f"member {s} step {i}")
            if record and not cfgs[s].aux.losses:
                assert not any(k.startswith("aux/") for k in want)  # another arm's terms stay out
    for s, solo in enumerate(solos):
        assert_same_tree(pack.member_state(s), solo.member_state(0), f"member {s}")


def test_an_aux_group_trains_row_views_of_the_pack_banks() -> None:
    cfgs = [tiny(seed=0), *[tiny(seed=s, aux__losses=["caus"]) for s in (1, 2)]]
    cfgs += [tiny(seed=3, aux__losses=["caus"], aux__apply_to="critic")]
    ag = pack_of(cfgs)
    both, critic = ag.groups
    assert [(g.start, g.stop) for g in ag.groups] == [(1, 3), (3, 4)]
    assert both.nets.critic.repr.flat.data_ptr() == ag.nets.critic.repr.flat[1].data_ptr()
    assert critic.nets.critic.repr.flat.data_ptr() == ag.nets.critic.repr.flat[3].data_ptr()
    assert isinstance(both.path, ManualPath) and isinstance(critic.path, ManualPath)
    assert both.path.owner_repr is None  # two owners' rows of a view: gathered at every step
    assert critic.path.owner_repr is not None  # one owner's rows: views
    before = ag.nets.repr_bank.clone()
    aux_step = both.path.aux
    ran: list[int] = []
    both.path.aux = lambda b, record: ran.append(1) or aux_step(b, record)  # type: ignore[method-assign]
    ag.update(batch(4))
    assert ran == [1]
    assert not torch.equal(before[1:3, 1:3], ag.nets.repr_bank[1:3, 1:3])  # written through the view


def test_a_members_state_loads_into_a_pack_of_another_composition() -> None:
    cfgs = [tiny(seed=0, aux__losses=a) for a in (["caus"], [], ["predict", "tc"])]
    cfgs += [tiny(seed=1, aux__losses=["predict", "tc"])]
    first = pack_of(cfgs)
    for i in range(2):
        first.update(batch(4, seed=i))
    # members 3 and 0 in a pack of their own, beside a fresh member of another arm
    order = [3, 2, 0]
    other = [cfgs[3], cfgs[2], cfgs[0]]
    second = pack_of([*other[:2], tiny(seed=5, aux__losses=["repeat"]), other[2]])
    fresh = pack_of([tiny(seed=5, aux__losses=["repeat"])]).member_state(0)
    second.load_member_states([first.member_state(order[0]), first.member_state(order[1]), fresh,
                               first.member_state(order[2])])  # fmt: skip
    b = batch(4, seed=7)
    first.update(b)
    rows = torch.tensor([3, 2, 1, 0])
    second.update(TrainBatch(*[None if v is None else v[rows] for v in vars(b).values()]))
    for mine, theirs in ((0, 3), (1, 2), (3, 0)):
        assert_same_tree(second.member_state(mine), first.member_state(theirs), f"member {theirs}")


def test_the_job_log_describes_each_member(monkeypatch: pytest.MonkeyPatch) -> None:
    from roboaux_lab.losses.predict import Predict

    monkeypatch.delattr(Predict, "head_grad")  # an arm whose aux step goes to autograd
    cfgs = [tiny(seed=0), tiny(seed=0, aux__losses=["caus"]), tiny(seed=0, aux__losses=["caus", "predict"])]
    ag = pack_of(cfgs)
    alone = [pack_of([c]).gradients for c in cfgs]
    assert [ag.gradients_of(s) for s in range(3)] == alone
    assert len(set(alone)) == 3 and ag.gradients == " | ".join(alone)
    assert alone[0].endswith("no separate aux step") and "predict has no closed form" in alone[2]


def test_the_job_log_names_the_arms_an_aux_pass_is_shared_with() -> None:
    # tc and caus read the same owners and 2 blocks each: one pass; prop reads 4 blocks: its own
    cfgs = [tiny(seed=0, aux__losses=[name]) for name in ("tc", "caus", "prop")]
    ag = pack_of(cfgs)
    alone = [pack_of([c]).gradients for c in cfgs]
    lines = [ag.gradients_of(s) for s in range(3)]
    shared = ["; aux pass shared with caus", "; aux pass shared with tc", ""]
    assert lines == [a + suffix for a, suffix in zip(alone, shared, strict=True)]
    assert not any("shared" in a for a in alone)


def test_what_a_pack_refuses() -> None:
    with pytest.raises(ValueError, match="contiguous"):
        pack_of([tiny(seed=0), tiny(seed=1, aux__losses=["caus"]), tiny(seed=2)])
    with pytest.raises(ValueError, match="pack_key"):
        pack_of([tiny(seed=0), tiny(seed=1, ddpg__tau=0.01)])
    with pytest.raises(ValueError, match="mixed pack"):
        _ = pack_of([tiny(seed=0), tiny(seed=1, aux__losses=["caus"])]).optim
