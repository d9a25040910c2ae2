"""Aux groups that share one representation pass (agent/gradients/shared.py): how many passes a
mixed pack runs, and each member's update, statistics and saved state bit for bit its own alone;
groups that cannot share (other owners, autograd) run their own step."""

from __future__ import annotations

from typing import Any

import pytest
import torch
from curve_helpers import assert_same_state, assert_stats_equal_solos
from lab_fixtures import tiny
from torch import Tensor

from roboaux_lab.agent.ddpg import PackAgent, TrainBatch
from roboaux_lab.agent.gradients import backprop
from roboaux_lab.agent.gradients.autograd import AutogradPath
from roboaux_lab.agent.gradients.shared import AuxStep
from roboaux_lab.config import RunConfig
from roboaux_lab.losses.temporal_coherence import TemporalCoherence

OBS, ACT, B = 17, 6, 16
FIG5 = [[], ["tc"], ["prop"], ["caus"], ["repeat"], ["predict"]]  # the study's order


def batch(members: int, seed: int, obs_all: bool) -> TrainBatch:
    g = torch.Generator().manual_seed(seed)

    def r(*shape: int) -> Tensor:
        return torch.randn(*shape, generator=g) * 0.3

    obs = [r(members, B, OBS) for _ in range(4)]
    return TrainBatch(
        *obs,
        r(members, B, ACT).tanh(),
        r(members, B, ACT).tanh(),
        r(members, B) / 0.3,
        r(members, B) / 0.3,
        (torch.rand(members, B, generator=g) > 0.8).float(),
        torch.rand(members, B, generator=g) > 0.3,  # some pairs masked out
        torch.cat(obs, 1) if obs_all else None,
    )


def pack_of(cfgs: list[RunConfig]) -> PackAgent:
    return PackAgent(cfgs, OBS, ACT, [torch.Generator().manual_seed(c.seed) for c in cfgs])


def count_passes(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """A list that grows by one at every representation forward of the manual path."""
    calls: list[int] = []
    plain = backprop.representation_fwd

    def counted(p: Any, x: Any) -> Any:
        calls.append(1)
        return plain(p, x)

    monkeypatch.setattr(backprop, "representation_fwd", counted)
    return calls


def equals_alone(cfgs: list[RunConfig], monkeypatch: pytest.MonkeyPatch, aux_passes: int) -> PackAgent:
    """Three updates of the pack (the second and third recorded, with and without obs_all):
    ``aux_passes`` representation passes besides the main step's each; every member's statistics
    and state those of its solo agent."""
    pack, solos = pack_of(cfgs), [pack_of([c]) for c in cfgs]
    b = batch(len(cfgs), 0, True)
    for c in pack.calibrations():
        c.measure(b.rows(c.start, c.stop, True))
    for s, solo in enumerate(solos):
        solo.calibrate(b.rows(s, s + 1, solo.pairs))
    calls = count_passes(monkeypatch)
    for i, record in enumerate([False, True, True]):
        b = batch(len(cfgs), i + 1, obs_all=i < 2)
        calls.clear()
        got = pack.update(b, record)
        assert len(calls) == 1 + aux_passes, f"step {i}: {len(calls) - 1} aux passes"
        assert_stats_equal_solos(got, solos, b, record, f"step {i}")
    for s, solo in enumerate(solos):
        assert_same_state(pack.member_state(s), solo.member_state(0), f"member {s}")
    return pack


ARMS: dict[str, tuple[list[list[str]], dict[str, Any], int]] = {
    "tc+caus": ([["tc"], ["caus"]], {}, 1),
    "tc+caus-critic": ([["tc"], ["caus"]], {"aux__apply_to": "critic"}, 1),  # one owner: parts per group
    "prop+repeat": ([["prop"], ["repeat"]], {}, 1),
    "figure5": (FIG5, {}, 3),  # tc+caus, prop+repeat, predict (one block: alone)
    # one loss under the normalisers of figure 8's first pack key: three groups, one pass
    "figure8": ([["caus"], [], ["caus"]], {"norm__name": "none"}, 1),
}


@pytest.mark.parametrize("arms", list(ARMS))
def test_arms_that_share_a_pass_equal_their_members_alone(
    arms: str, kernel_path: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    losses, over, passes = ARMS[arms]
    cfgs = [tiny(seed=s, aux__losses=a, **over) for a in losses for s in (0, 1)]
    if arms == "figure8":  # the second caus arm: the initial normaliser (an arm of its own)
        cfgs[4:] = [tiny(seed=s, aux__losses=["caus"], norm__name="initial") for s in (0, 1)]
    pack = equals_alone(cfgs, monkeypatch, passes)
    shared = [idx for idx, step in pack.passes if step is not None]
    assert len(shared) == 1 + (arms == "figure5") and all(len(idx) == 2 for idx in shared)


def test_other_owners_do_not_share(monkeypatch: pytest.MonkeyPatch) -> None:
    cfgs = [tiny(seed=s, aux__losses=["tc"]) for s in (0, 1)]
    cfgs += [tiny(seed=s, aux__losses=["caus"], aux__apply_to="critic") for s in (0, 1)]
    pack = equals_alone(cfgs, monkeypatch, 2)
    assert [step for _, step in pack.passes] == [None, None]


def test_a_group_on_autograd_does_not_share(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delattr(TemporalCoherence, "grad")  # tc has no closed form: its aux step is autograd's
    cfgs = [tiny(seed=s, aux__losses=a) for a in (["tc"], ["caus"]) for s in (0, 1)]
    pack = equals_alone(cfgs, monkeypatch, 1)  # caus alone; autograd runs its own forward
    assert isinstance(pack.groups[0].path, AutogradPath)
    assert [step for _, step in pack.passes] == [None, None]


def test_a_shared_step_refuses_paths_that_cannot_share() -> None:
    cfgs = [tiny(seed=0, aux__losses=["tc"]), tiny(seed=0, aux__losses=["prop"])]
    pack = pack_of(cfgs)
    with pytest.raises(ValueError, match="one share key"):
        AuxStep([g.path for g in pack.groups])  # type: ignore[misc]
