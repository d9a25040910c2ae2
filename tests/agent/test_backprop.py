"""The hand-written backward passes (ddpg.backprop = manual) give autograd's gradients."""

from __future__ import annotations

from typing import Any

import pytest
import torch
from lab_fixtures import tiny
from torch import Tensor

from roboaux_lab.agent import backprop as bp
from roboaux_lab.agent.ddpg import PackAgent, TrainBatch
from roboaux_lab.stacked import block, dense_block

OBS, B = 5, 16


def batch(members: int, act: int, seed: int = 1) -> TrainBatch:
    g = torch.Generator().manual_seed(seed)

    def r(*shape: int, scale: float = 0.3) -> Tensor:
        return torch.randn(*shape, generator=g) * scale

    return TrainBatch(
        r(members, B, OBS),
        r(members, B, OBS),
        r(members, B, OBS),
        r(members, B, OBS),
        r(members, B, act).tanh(),
        r(members, B, act).tanh(),
        r(members, B, scale=1.0),
        r(members, B, scale=1.0),
        (torch.rand(members, B, generator=g) > 0.8).float(),
        torch.rand(members, B, generator=g) > 0.3,  # some pairs masked out
    )


def step_grads(cfg: Any, members: int, act: int) -> dict[str, list[Tensor]]:
    """The flat gradients one update hands to each optimiser, with the update itself."""
    ag = PackAgent(cfg, OBS, act, [torch.Generator().manual_seed(s) for s in range(members)])
    b = batch(members, act)
    if ag.norm.needs_calibration:
        ag.calibrate(b)
    out: dict[str, list[Tensor]] = {}
    for name, opt in (("main", ag.main_opt), ("aux", ag.aux_opt)):
        if opt is not None:
            opt.step = lambda flats, name=name: out.setdefault(name, [f.clone() for f in flats])  # type: ignore[method-assign]
    torch.set_grad_enabled(True)
    ag.update(b, record=True)
    return out


CASES: list[dict[str, Any]] = [
    {},
    {"aux__losses": ["tc", "prop", "caus", "repeat"]},
    {"aux__losses": ["caus"], "aux__apply_to": "critic", "norm__name": "none"},
    {"aux__losses": ["tc", "repeat"], "aux__apply_to": "actor", "norm__name": "none"},
    {
        "aux__losses": ["prop", "caus"],
        "norm__name": "clip",
        "norm__clip_mode": "global",
        "norm__clip_value": 0.01,
    },
    {"aux__losses": ["caus", "tc"], "norm__name": "clip", "norm__clip_value": 0.01},
    {"aux__losses": ["caus", "prop"], "norm__name": "initial"},
    {"aux__losses": ["tc"], "net__layer_norm": False},
    {
        "aux__losses": ["repeat"],
        "net__depth": 3,
        "fidelity__legacy_dup_l2": True,
        "aux__weights": {"repeat": 3.0},
    },
    {"aux__losses": ["caus"], "norm__main_losses": False, "fidelity__legacy_actor_aux_bug": True},
]


@pytest.mark.parametrize("members", [1, 3])
@pytest.mark.parametrize("act", [1, 2])  # one action: the 1-wide output paths
@pytest.mark.parametrize("case", CASES, ids=lambda c: ",".join(f"{k}={v}" for k, v in c.items()) or "plain")
def test_manual_gradients_equal_autograd(
    case: dict[str, Any], act: int, members: int, kernel_path: str
) -> None:
    manual = step_grads(tiny(**case), members, act)
    auto = step_grads(tiny(ddpg__backprop="autograd", **case), members, act)
    assert manual.keys() == auto.keys()
    for name in auto:
        for m, a in zip(manual[name], auto[name], strict=True):
            assert torch.count_nonzero(a) > 0  # the comparison is not between zeros
            torch.testing.assert_close(m, a, rtol=1e-4, atol=1e-6 * float(a.abs().max()))


def test_the_manual_paths_are_taken_only_where_they_apply() -> None:
    def paths(**kw: Any) -> tuple[bool, bool]:
        ag = PackAgent(tiny(**kw), OBS, 2, [torch.Generator().manual_seed(0)])
        return ag.manual_main, ag.manual_aux

    assert paths(aux__losses=["caus", "tc"]) == (True, True)
    assert paths(aux__losses=["caus", "predict"]) == (True, False)  # predict has no analytic gradient
    assert paths(aux__losses=["caus"], aux__update="joint") == (False, False)
    assert paths(aux__losses=["caus"], ddpg__backprop="autograd") == (False, False)


def test_block_backward_matches_autograd(kernel_path: str) -> None:
    gens = [torch.Generator().manual_seed(s) for s in range(2)]
    p: dict[str, Tensor] = {}
    dense_block(p, "l", 7, 6, gens, layer_norm=True)
    p = {k: (v + 0.1 * torch.randn(v.shape)).requires_grad_() for k, v in p.items()}
    x = torch.randn(2, 9, 7, requires_grad=True)
    gy = torch.randn(2, 9, 6)
    ref = torch.autograd.grad((block(p, "l", x) * gy).sum(), [x, *p.values()])
    with torch.no_grad():
        out, cache = bp.block_fwd(p, "l", x)
        grads: dict[str, Tensor] = {}
        gx = bp.block_bwd(p, "l", cache, gy, grads)
    if kernel_path == "torch":
        assert torch.equal(out, block(p, "l", x))  # the forward is the reference's, bit for bit
    else:
        torch.testing.assert_close(out, block(p, "l", x), rtol=1e-5, atol=1e-6)
    for mine, theirs in zip([gx, *(grads[k] for k in p)], ref, strict=True):
        torch.testing.assert_close(mine, theirs, rtol=1e-5, atol=1e-6)
