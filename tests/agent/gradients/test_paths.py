"""The two gradient paths: the same gradients, the switch runs the one it names, the manual path
refuses what it does not implement, and the job log says who computed what."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
import torch
import torch.nn.functional as F
from lab_fixtures import tiny
from torch import Tensor

from roboaux_lab.agent import fused, networks
from roboaux_lab.agent.ddpg import PackAgent, TrainBatch
from roboaux_lab.agent.gradients import GradientPathError, checks
from roboaux_lab.agent.gradients.autograd import AutogradPath
from roboaux_lab.agent.gradients.manual import ManualPath
from roboaux_lab.config import ConfigError
from roboaux_lab.stacked import LN_EPS, Params, linear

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


def agent(cfg: Any, members: int = 1, act: int = 2) -> PackAgent:
    return PackAgent(cfg, OBS, act, [torch.Generator().manual_seed(s) for s in range(members)])


def step_grads(cfg: Any, members: int, act: int) -> dict[str, list[Tensor]]:
    """The flat gradients one update hands to each optimiser, with the update itself."""
    ag = agent(cfg, members, act)
    b = batch(members, act)
    if ag.norm.needs_calibration:
        ag.calibrate(b)
    out: dict[str, list[Tensor]] = {}
    for name, opt in (("main", ag.optim.main), ("aux", ag.optim.aux)):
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
    auto = step_grads(tiny(ddpg__backprop="autograd", **case), members, act)  # the fused op on "c"
    assert manual.keys() == auto.keys()
    for name in auto:
        for m, a in zip(manual[name], auto[name], strict=True):
            assert torch.count_nonzero(a) > 0  # the comparison is not between zeros
            torch.testing.assert_close(m, a, rtol=1e-4, atol=1e-6 * float(a.abs().max()))


# --- the switch -----------------------------------------------------------------------------

SELECTED = [
    # (ddpg.backprop, overrides, diagnose, the steps that ran, the job log's account)
    ("manual", {"aux__losses": ["caus"]}, False, ["manual.main", "manual.aux"],
     "main and aux steps: manual ({ops}), autograd (torch ops) on the one diagnostics step per epoch"),
    ("manual", {"aux__losses": ["caus"]}, True, ["manual.main", "autograd.aux"], None),
    ("manual", {"aux__losses": ["caus"], "loop__diag_every_epoch": False}, False,
     ["manual.main", "manual.aux"], "main and aux steps: manual ({ops})"),
    ("manual", {"aux__losses": ["caus", "predict"]}, False, ["manual.main", "manual.aux"],
     "main and aux steps: manual ({ops}), autograd (torch ops) on the one diagnostics step per epoch"),
    ("manual", {"aux__losses": ["caus"], "aux__update": "joint"}, False, ["autograd.main"],
     "main step: autograd (torch ops; aux.update = joint puts the aux terms in the main losses); "
     "no separate aux step"),
    ("manual", {}, False, ["manual.main"], "main step: manual ({ops}); no separate aux step"),
    ("autograd", {"aux__losses": ["caus"]}, False, ["autograd.main", "autograd.aux"],
     "main and aux steps: autograd ({ops})"),
    ("autograd", {"aux__losses": ["caus"]}, True, ["autograd.main", "autograd.aux"], None),
    ("autograd", {}, False, ["autograd.main"], "main step: autograd ({ops}); no separate aux step"),
]  # fmt: skip


@pytest.mark.parametrize(("backprop", "overrides", "diagnose", "ran", "log"), SELECTED)
def test_ddpg_backprop_runs_the_path_it_names(
    backprop: str,
    overrides: dict[str, Any],
    diagnose: bool,
    ran: list[str],
    log: str | None,
    kernel_path: str,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    calls: list[str] = []

    def spy(fn: Callable[..., Any], label: str) -> Callable[..., Any]:
        def wrapped(*args: Any, **kwargs: Any) -> Any:
            calls.append(label)
            return fn(*args, **kwargs)

        return wrapped

    for cls in (ManualPath, AutogradPath):
        for step in ("main", "aux"):
            monkeypatch.setattr(cls, step, spy(getattr(cls, step), f"{cls.name}.{step}"))
    ag = agent(tiny(ddpg__backprop=backprop, **overrides))
    ag.update(batch(1, 2), record=True, diagnose=diagnose)
    assert calls == ran
    ops = "fused C kernels" if kernel_path == "c" else "torch ops"
    if log is not None:
        assert ag.gradients == log.format(ops=ops)
    # autograd runs the fused op only where it is the configured path (the fallbacks keep their bits)
    assert ag.autograd.fused is (fused.ln_relu if backprop == "autograd" and kernel_path == "c" else None)


# --- what the manual path refuses -----------------------------------------------------------


def _refused(monkeypatch: pytest.MonkeyPatch, match: str) -> None:
    with pytest.raises(GradientPathError, match=match) as err:
        agent(tiny(aux__losses=["caus"]))
    assert isinstance(err.value, ConfigError) and "\n" not in str(err.value)  # the CLI's one line
    assert "set ddpg.backprop = autograd" in str(err.value)
    agent(tiny(aux__losses=["caus"], ddpg__backprop="autograd")).update(batch(1, 2))  # autograd trains it
    monkeypatch.undo()
    agent(tiny(aux__losses=["caus"]))  # and the networks as they are pass


def test_another_activation_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    def gelu_block(p: Params, name: str, x: Tensor) -> Tensor:
        h = linear(x, p[f"{name}.w"], p[f"{name}.b"])
        h = torch.addcmul(p[f"{name}.ln_b"], F.layer_norm(h, h.shape[-1:], eps=LN_EPS), p[f"{name}.ln_g"])
        return F.gelu(h)

    monkeypatch.setattr(networks, "block", gelu_block)
    _refused(monkeypatch, "actor's forward differs")


def test_the_action_entering_elsewhere_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    def action_first(p: Params, z: Tensor, a: Tensor) -> Tensor:
        h = networks.block(p, "q.h", torch.cat([a, z], -1))
        return linear(h, p["q.out.w"], p["q.out.b"]).squeeze(-1)

    monkeypatch.setattr(networks, "critic_head", action_first)
    _refused(monkeypatch, "critic's forward differs")


def test_another_layer_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    plain = checks.init_critic

    def deeper(*args: Any) -> Params:
        p = plain(*args)
        return {**p, "q.h2.w": p["q.out.w"]}

    monkeypatch.setattr(checks, "init_critic", deeper)
    _refused(monkeypatch, "critic's layers")


def test_a_normaliser_without_slopes_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    class NoSlopes:
        def main(self, loss: Tensor) -> Tensor:
            return loss

    class Registry:
        def get(self, name: str) -> type:
            return NoSlopes

    monkeypatch.setattr(checks, "NORMALISERS", Registry())
    _refused(monkeypatch, "has no main_slope, aux_slope, grads")


def test_the_check_draws_nothing_from_the_members_generators() -> None:
    made = {}
    for backprop in ("manual", "autograd"):
        gens = [torch.Generator().manual_seed(4)]
        ag = PackAgent(tiny(aux__losses=["caus"], ddpg__backprop=backprop), OBS, 2, gens)
        made[backprop] = (gens[0].get_state(), ag.nets.repr_bank.clone(), ag.nets.critic_bank.clone())
    for mine, theirs in zip(made["manual"], made["autograd"], strict=True):
        assert torch.equal(mine, theirs)
