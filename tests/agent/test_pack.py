"""One DDPG update against a plain PyTorch reference (on every gradient path), and where every
gradient goes."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from lab_fixtures import tiny
from torch import Tensor

from roboaux_lab.agent.ddpg import PackAgent, TrainBatch, aux_owners
from roboaux_lab.config import RunConfig

OBS, ACT, B = 5, 2, 16


def batch(members: int = 1, seed: int = 0, done: float = 0.0) -> TrainBatch:
    g = torch.Generator().manual_seed(seed)

    def r(*shape: int) -> Tensor:
        return torch.randn(*shape, generator=g)

    return TrainBatch(
        r(members, B, OBS),
        r(members, B, OBS),
        r(members, B, OBS),
        r(members, B, OBS),
        r(members, B, ACT).tanh(),
        r(members, B, ACT).tanh(),
        r(members, B),
        r(members, B),
        torch.full((members, B), done),
        torch.ones(members, B, dtype=torch.bool),
    )


def agent(cfg: RunConfig, members: int = 1) -> PackAgent:
    return PackAgent(cfg, OBS, ACT, [torch.Generator().manual_seed(s) for s in range(members)])


# --- an independent reference of one update (S = 1, no aux, no normalisation) -------------------


def _block(x: Tensor, p: dict[str, Tensor], name: str) -> Tensor:
    h = x @ p[f"{name}.w"] + p[f"{name}.b"]
    h = F.layer_norm(h, h.shape[-1:], eps=1e-12) * p[f"{name}.ln_g"] + p[f"{name}.ln_b"]
    return torch.relu(h)


def _mu(p: dict[str, Tensor], s: Tensor) -> Tensor:
    return torch.tanh(_block(_block(s, p, "repr.0"), p, "repr.1") @ p["pi.w"] + p["pi.b"])


def _q(p: dict[str, Tensor], s: Tensor, a: Tensor) -> Tensor:
    z = _block(_block(s, p, "repr.0"), p, "repr.1")
    h = _block(torch.cat([z, a], -1), p, "q.h")
    return (h @ p["q.out.w"] + p["q.out.b"]).squeeze(-1)


def params(ag: PackAgent) -> tuple[dict[str, Tensor], ...]:
    """actor, critic, actor', critic'."""
    n = ag.nets
    return n.actor.params, n.critic.params, n.actor_t.params, n.critic_t.params


def reference_update(ag: PackAgent, b: TrainBatch, cfg: RunConfig) -> tuple[dict[str, Tensor], ...]:
    a_p, c_p, at_p, ct_p = params(ag)
    actor = {k: v.detach()[0].clone().requires_grad_() for k, v in a_p.items()}
    critic = {k: v.detach()[0].clone().requires_grad_() for k, v in c_p.items()}
    actor_t = {k: v.detach()[0].clone() for k, v in at_p.items()}
    critic_t = {k: v.detach()[0].clone() for k, v in ct_p.items()}
    s0, s1, a, r, done = b.obs0[0], b.obs1[0], b.act[0], b.rew[0], b.done[0]
    with torch.no_grad():
        y = r + (1 - done) * cfg.ddpg.gamma * _q(critic_t, s1, _mu(actor_t, s1))
    kernels = [k for k in critic if k.endswith(".w")]
    l2 = sum(0.5 * cfg.ddpg.critic_l2 * critic[k].square().sum() for k in kernels)
    critic_loss = (_q(critic, s0, a) - y).square().mean() + l2
    actor_loss = -_q(critic, s0, _mu(actor, s0)).mean()
    ga = torch.autograd.grad(actor_loss, list(actor.values()))  # the actor's parameters only
    gc = torch.autograd.grad(critic_loss, list(critic.values()))
    opt_a = torch.optim.Adam(list(actor.values()), lr=cfg.ddpg.actor_lr, eps=1e-8)
    opt_c = torch.optim.Adam(list(critic.values()), lr=cfg.ddpg.critic_lr, eps=1e-8)
    for p, g in [*zip(actor.values(), ga, strict=True), *zip(critic.values(), gc, strict=True)]:
        p.grad = g
    opt_a.step()
    opt_c.step()
    tau = cfg.ddpg.tau
    new_at = {k: (1 - tau) * actor_t[k] + tau * actor[k].detach() for k in actor}
    new_ct = {k: (1 - tau) * critic_t[k] + tau * critic[k].detach() for k in critic}
    return actor, critic, new_at, new_ct


@pytest.mark.parametrize("done", [0.0, 1.0])
def test_one_update_matches_a_plain_pytorch_ddpg_step(done: float, gradient_path: str) -> None:
    cfg = tiny(norm__name="none", ddpg__tau=0.05, net__width=8, ddpg__backprop=gradient_path)
    ag = agent(cfg)
    b = batch(done=done)
    refs = reference_update(ag, b, cfg)
    ag.update(b)
    for mine, ref in zip(params(ag), refs, strict=True):
        for k in ref:
            torch.testing.assert_close(mine[k][0].detach(), ref[k].detach(), rtol=1e-5, atol=1e-7)


def test_targets_never_require_gradients_and_only_move_by_tau() -> None:
    cfg = tiny(aux__losses=["caus"])
    ag = agent(cfg)
    _, critic, actor_t, critic_t = params(ag)
    assert not any(v.requires_grad for v in [*actor_t.values(), *critic_t.values()])
    before = {k: v.clone() for k, v in critic_t.items()}
    ag.update(batch())
    for k, v in critic_t.items():
        torch.testing.assert_close(v, (1 - cfg.ddpg.tau) * before[k] + cfg.ddpg.tau * critic[k].detach())


def _aux_grad_owners(cfg: RunConfig) -> set[str]:
    """Which parameter groups the combined aux loss has a non-zero gradient on."""
    ag = agent(cfg)
    b = batch()
    actor, critic, _, _ = params(ag)
    groups = {f"actor.{k}": v for k, v in actor.items()} | {f"critic.{k}": v for k, v in critic.items()}
    groups |= {f"head.{key}.{k}": v for key, h in ag.nets.heads.items() for k, v in h.params.items()}
    terms = (ag.objective.combine(ag.aux_terms(o, b)) for o in ag.objective.owners)
    total = sum(terms, torch.zeros(1))
    grads = torch.autograd.grad(total.sum(), list(groups.values()), allow_unused=True)
    hit = {name for name, g in zip(groups, grads, strict=True) if g is not None and g.abs().sum() > 0}
    return {".".join(n.split(".")[:2]) for n in hit}


@pytest.mark.parametrize(
    ("apply_to", "expected"),
    [
        ("critic", {"critic.repr"}),
        ("actor", {"actor.repr"}),
        ("both", {"actor.repr", "critic.repr"}),
    ],
)
def test_an_aux_loss_reaches_only_the_representation_it_is_applied_to(
    apply_to: str, expected: set[str]
) -> None:
    assert _aux_grad_owners(tiny(aux__losses=["caus", "tc"], aux__apply_to=apply_to)) == expected


def test_the_released_code_never_reached_the_actor() -> None:
    bug = tiny(
        aux__losses=["caus"],
        aux__apply_to="actor",
        fidelity__legacy_ignore_apply_to=True,
        fidelity__legacy_actor_aux_bug=True,
    )
    assert aux_owners(bug) == ["critic"]  # --aux-apply ignored, and the actor side is dead
    assert _aux_grad_owners(bug) == {"critic.repr"}
    assert aux_owners(
        tiny(aux__losses=["caus"], aux__apply_to="actor", fidelity__legacy_ignore_apply_to=True)
    ) == ["actor", "critic"]


def test_predict_trains_its_head_and_the_representation_unless_legacy() -> None:
    fixed = agent(tiny(aux__losses=["predict"], aux__apply_to="critic"))
    legacy = agent(
        tiny(aux__losses=["predict"], aux__apply_to="critic", fidelity__legacy_predict_head_only=True)
    )
    with_caus = agent(
        tiny(aux__losses=["predict", "caus"], aux__apply_to="critic", fidelity__legacy_predict_head_only=True)
    )
    head = fixed.nets.heads["critic/predict"]
    assert fixed.nets.critic.repr in fixed.optim.aux_sets and head in fixed.optim.aux_sets
    assert legacy.optim.aux_sets == [legacy.nets.heads["critic/predict"]]
    assert with_caus.nets.critic.repr in with_caus.optim.aux_sets  # another loss brings g back in, as coded
    before = legacy.nets.critic.repr.flat.clone()
    head_before = legacy.nets.heads["critic/predict"].flat.clone()
    legacy.autograd.aux(batch(), False)
    torch.testing.assert_close(legacy.nets.critic.repr.flat, before)
    assert not torch.equal(legacy.nets.heads["critic/predict"].flat, head_before)


def test_the_separate_aux_step_runs_on_updated_parameters_with_its_own_adam() -> None:
    cfg = tiny(aux__losses=["caus"], aux__apply_to="critic")
    ag = agent(cfg)
    b = batch()
    aux, main = ag.optim.aux, ag.optim.main
    assert aux is not None and aux.m[0] is not main.m[0]
    ag.update(b)
    assert float(aux.t) == 1.0 and float(main.t) == 1.0
    assert aux.lrs == [cfg.ddpg.critic_lr]  # thesis: the respective learning rate
    legacy = agent(tiny(aux__losses=["caus"], aux__apply_to="critic", fidelity__legacy_aux_lr_actor=True))
    assert legacy.optim.aux is not None and legacy.optim.aux.lrs == [cfg.ddpg.actor_lr]


def test_joint_update_adds_the_aux_terms_to_the_main_losses() -> None:
    cfg = tiny(aux__losses=["caus"], aux__update="joint", norm__name="none")
    joint, plain = agent(cfg), agent(tiny(norm__name="none"))
    assert joint.optim.aux is None
    b = batch()
    # the critic's gradient of the joint loss is the RL gradient plus the aux term's, on g only
    aux_term = joint.objective.combine(joint.aux_terms("critic", b))
    critic_repr = [joint.nets.critic.params[k] for k in joint.nets.critic.repr.shapes]
    g_aux = torch.autograd.grad(aux_term.sum(), critic_repr)
    got: dict[str, list[Tensor]] = {}
    for name, ag in (("joint", joint), ("plain", plain)):
        ag.optim.main.step = lambda flats, name=name: got.setdefault(name, [f.clone() for f in flats])  # type: ignore[method-assign]
        ag.update(b)
    # the optimiser's order: actor g, actor head, critic g, critic head
    expected = got["plain"][2] + joint.nets.critic.repr.flatten(list(g_aux))
    torch.testing.assert_close(got["joint"][2], expected, rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(got["joint"][3], got["plain"][3])  # the head: no aux term
    assert float(g_aux[0].abs().sum()) > 0


def test_legacy_dup_l2_doubles_the_critic_representation_kernels_only() -> None:
    plain, dup = agent(tiny()), agent(tiny(fidelity__legacy_dup_l2=True))
    c = tiny().ddpg.critic_l2
    assert plain.objective.l2 == {"repr.0.w": c, "repr.1.w": c, "q.h.w": c, "q.out.w": c}
    assert dup.objective.l2 == {"repr.0.w": 2 * c, "repr.1.w": 2 * c, "q.h.w": c, "q.out.w": c}
    l2 = [ag.objective.critic_l2(ag.nets.critic.params)[0].detach() for ag in (dup, plain)]
    assert float(l2[0]) > float(l2[1])


@pytest.mark.parametrize("losses", [["caus", "predict"], ["caus", "tc"]])  # aux step: autograd, manual
def test_members_of_a_pack_do_not_touch_each_other(losses: list[str], gradient_path: str) -> None:
    cfg = tiny(aux__losses=losses, ddpg__backprop=gradient_path)
    ag, solo = agent(cfg, members=3), agent(cfg, members=1)
    with torch.no_grad():
        ag.nets.critic.repr.flat[2] = float("nan")
    b = batch(members=3)
    for diagnose in (False, True):
        ag.update(b, record=True, diagnose=diagnose)
        solo.update(TrainBatch(*[None if v is None else v[:1] for v in vars(b).values()]), True, diagnose)
    for mine, theirs in zip(params(ag), params(solo), strict=True):
        for k in mine:
            assert torch.equal(mine[k][0], theirs[k][0]), k  # bit for bit
    assert torch.isfinite(ag.nets.actor.repr.flat[:2]).all()


def test_arms_with_one_seed_share_initialisation_and_noise_draws() -> None:
    # common random numbers: a predict head must not shift the actor's init or noise stream
    gens = {name: [torch.Generator().manual_seed(3)] for name in ("base", "pred")}
    base = PackAgent(tiny(), OBS, ACT, gens["base"])
    pred = PackAgent(tiny(aux__losses=["predict", "caus"]), OBS, ACT, gens["pred"])
    for k in base.actor:
        assert torch.equal(base.actor[k], pred.actor[k])
    assert base.nets.heads == {} and set(pred.nets.heads) == {"actor/predict", "critic/predict"}
    assert torch.equal(gens["base"][0].get_state(), gens["pred"][0].get_state())
    assert pred.nets.heads["actor/predict"].params["pred.out.w"].abs().sum() > 0
