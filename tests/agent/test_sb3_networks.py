"""The switches the sb3 profile is made of, on the agent: PyTorch's init, the action at the
critic's input (and what the critic's aux losses then read), no critic L2, and one update of the
profile against a plain PyTorch DDPG step of SB3's networks."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F
from lab_fixtures import tiny
from test_pack import ACT, OBS, agent, batch, params
from torch import Tensor

from roboaux_lab.agent.ddpg import TrainBatch
from roboaux_lab.agent.gradients import GradientPathError
from roboaux_lab.agent.networks import critic, init_actor, init_critic
from roboaux_lab.config import NetConfig
from roboaux_lab.losses import AUX_LOSSES, AuxBatch


def _gens(n: int = 1) -> list[torch.Generator]:
    return [torch.Generator().manual_seed(s) for s in range(n)]


def test_torch_init_is_torch_nn_linear_s_and_glorot_stays() -> None:
    net = NetConfig(width=256, layer_norm=False, init="torch")
    obs, act = 40, 6
    c = init_critic(obs, act, NetConfig(256, layer_norm=False, init="torch", critic_action="input"), _gens())
    for p, layers in ((init_actor(obs, act, net, _gens()), {"repr.0": obs, "repr.1": 256, "pi": 256}),
                      (c, {"repr.0": obs + act, "repr.1": 256, "q.out": 256})):  # fmt: skip
        for name, fan_in in layers.items():
            bound = 1 / math.sqrt(fan_in)  # kaiming_uniform(a=sqrt(5)) and nn.Linear's bias
            w, b = p[f"{name}.w"], p[f"{name}.b"]
            assert float(w.abs().max()) <= bound and float(b.abs().max()) <= bound
            assert float(b.abs().min()) > 0  # drawn, not zero
            assert float(w.abs().max()) > 0.9 * bound, f"{name}.w fills its range"
            assert abs(float(w.std()) - bound / math.sqrt(3)) < 0.1 * bound  # U(-b, b): std b/sqrt(3)
    ref = torch.nn.Linear(obs, 256)  # the same bounds as torch's own layer
    with torch.no_grad():
        assert float(ref.weight.abs().max()) <= 1 / math.sqrt(obs) >= float(ref.bias.abs().max())
    g = init_actor(obs, act, NetConfig(width=256), _gens())  # the default: TF's Glorot, zero biases
    lim = math.sqrt(6 / (obs + 256))
    assert float(g["repr.0.w"].abs().max()) <= lim and float(g["repr.0.b"].abs().max()) == 0
    assert float(g["pi.w"].abs().max()) <= 3e-3 and float(g["pi.b"].abs().max()) == 0


def test_init_draws_each_member_from_its_own_generator() -> None:
    net = NetConfig(width=8, init="torch")
    pack = init_critic(OBS, ACT, net, _gens(3))
    solo = init_critic(OBS, ACT, net, [torch.Generator().manual_seed(2)])
    for k, v in pack.items():
        assert torch.equal(v[2], solo[k][0]), k


def _sb3_critic(p: dict[str, Tensor]) -> torch.nn.Sequential:
    """SB3's MlpPolicy critic, qf0 = Linear -> ReLU -> Linear -> ReLU -> Linear, with our weights."""
    layers = []
    for name in ("repr.0", "repr.1", "q.out"):
        w = p[f"{name}.w"][0]
        lin = torch.nn.Linear(*w.shape)
        with torch.no_grad():
            lin.weight.copy_(w.T)
            lin.bias.copy_(p[f"{name}.b"][0, 0])
        layers += [lin, torch.nn.ReLU()]
    return torch.nn.Sequential(*layers[:-1])


def test_action_at_the_critic_input_is_sb3_s_critic() -> None:
    net = NetConfig(width=8, layer_norm=False, critic_action="input", init="torch")
    p = init_critic(OBS, ACT, net, _gens())
    assert list(p) == ["repr.0.w", "repr.0.b", "repr.1.w", "repr.1.b", "q.out.w", "q.out.b"]
    assert p["repr.0.w"].shape == (1, OBS + ACT, 8)  # depth hidden layers, not depth + 1
    x, a = torch.randn(1, 5, OBS), torch.rand(1, 5, ACT) * 2 - 1
    ref = _sb3_critic(p)(torch.cat([x[0], a[0]], -1)).squeeze(-1)
    torch.testing.assert_close(critic(p, x, a)[0], ref, rtol=1e-5, atol=1e-6)


def test_manual_path_refuses_the_action_at_the_input_and_the_sb3_profile_runs_autograd() -> None:
    with pytest.raises(GradientPathError, match=r"net\.critic_action = input.*set ddpg\.backprop = autograd"):
        agent(tiny(net__critic_action="input"))  # manual, the default
    with pytest.raises(GradientPathError, match=r"net\.critic_action = input"):
        agent(tiny("sb3", ddpg__backprop="manual"))
    # the job log; without LayerNorm there is nothing for the fused op to run
    assert agent(tiny("sb3")).gradients == "main step: autograd (torch ops); no separate aux step"
    assert agent(tiny("sb3", aux__losses=["caus"])).gradients == "main and aux steps: autograd (torch ops)"


def test_the_critic_s_aux_losses_read_s_with_the_transition_s_own_action() -> None:
    # z_c = g_c([s, a]): z0 and z1 with a_j, zk and zk1 with a_k (docs/fidelity.md)
    ag = agent(tiny("sb3", aux__losses=["tc", "caus"]))
    b = batch()
    got = ag.aux_terms("critic", b)
    g = ag.nets.critic.params

    def z(obs: Tensor, act: Tensor) -> Tensor:
        h = torch.cat([obs, act], -1)
        for i in range(2):
            h = torch.relu(h @ g[f"repr.{i}.w"] + g[f"repr.{i}.b"])
        return h

    aux = AuxBatch(z(b.obs0, b.act), z(b.obs1, b.act), z(b.obsk, b.actk), z(b.obsk1, b.actk),
                   b.act, b.actk, b.rew, b.rewk, b.mask, b.obs1, None)  # fmt: skip
    for name in ("tc", "caus"):
        want = AUX_LOSSES.get(name)()(aux, 10.0)
        torch.testing.assert_close(got[f"critic/{name}"], want, rtol=1e-5, atol=1e-7)
    other = batch()
    other.act = -b.act
    assert not torch.equal(ag.aux_terms("critic", other)["critic/tc"], got["critic/tc"])
    torch.testing.assert_close(ag.aux_terms("actor", other)["actor/tc"], ag.aux_terms("actor", b)["actor/tc"])


def test_critic_l2_zero_has_no_term_on_either_path() -> None:
    for backprop in ("manual", "autograd"):
        ag = agent(tiny(ddpg__critic_l2=0.0, ddpg__backprop=backprop))
        assert ag.objective.l2 == {} and ag.objective.critic_l2(ag.nets.critic.params) is None
        stats = ag.update(batch(), record=True)[0].stats  # the main step's
        assert torch.isfinite(stats["train/loss_critic"]).all()


def _sb3_update(
    ag_params: tuple[dict[str, Tensor], ...], b: TrainBatch, lr: float, tau: float, gamma: float
) -> tuple[dict[str, Tensor], ...]:
    """One DDPG step of SB3's networks in plain PyTorch: MSE critic loss, -mean Q actor loss, Adam
    (lr, eps 1e-8) for each, Polyak targets; both losses on the parameters before the step."""
    a_p, c_p, at_p, ct_p = ({k: v.detach()[0].clone() for k, v in p.items()} for p in ag_params)
    actor = {k: v.requires_grad_() for k, v in a_p.items()}
    crit = {k: v.requires_grad_() for k, v in c_p.items()}

    def mlp(p: dict[str, Tensor], x: Tensor, out: str) -> Tensor:
        h = torch.relu(F.linear(x, p["repr.0.w"].T, p["repr.0.b"][0]))
        h = torch.relu(F.linear(h, p["repr.1.w"].T, p["repr.1.b"][0]))
        return F.linear(h, p[f"{out}.w"].T, p[f"{out}.b"][0])

    def q(p: dict[str, Tensor], s: Tensor, a: Tensor) -> Tensor:
        return mlp(p, torch.cat([s, a], -1), "q.out").squeeze(-1)

    s0, s1, a, r, d = b.obs0[0], b.obs1[0], b.act[0], b.rew[0], b.done[0]
    with torch.no_grad():
        y = r + (1 - d) * gamma * q(ct_p, s1, torch.tanh(mlp(at_p, s1, "pi")))
    critic_loss = F.mse_loss(q(crit, s0, a), y)
    actor_loss = -q({k: v.detach() for k, v in crit.items()}, s0, torch.tanh(mlp(actor, s0, "pi"))).mean()
    ga = torch.autograd.grad(actor_loss, list(actor.values()))
    gc = torch.autograd.grad(critic_loss, list(crit.values()))
    for ps, gs in ((actor, ga), (crit, gc)):
        opt = torch.optim.Adam(list(ps.values()), lr=lr, eps=1e-8)
        for v, g in zip(ps.values(), gs, strict=True):
            v.grad = g
        opt.step()
    new_t = [{k: (1 - tau) * t[k] + tau * o[k].detach() for k in o} for o, t in ((actor, at_p), (crit, ct_p))]
    return actor, crit, *new_t


def test_one_sb3_profile_update_is_a_plain_pytorch_step_of_sb3_s_networks() -> None:
    cfg = tiny("sb3", net__width=8, ddpg__tau=0.05)
    for done in (0.0, 1.0):
        ag = agent(cfg)
        b = batch(done=done)
        refs = _sb3_update(params(ag), b, 1e-3, 0.05, cfg.ddpg.gamma)
        ag.update(b)
        for mine, ref in zip(params(ag), refs, strict=True):
            for k in ref:
                torch.testing.assert_close(mine[k][0].detach(), ref[k].detach(), rtol=1e-5, atol=1e-7)
