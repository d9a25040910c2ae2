"""The four loss normalisers (thesis chapter 6) and combine_aux, against hand-computed values."""

from __future__ import annotations

from typing import Any

import pytest
import torch
from torch import Tensor
from torch.testing import assert_close

from roboaux_lab.config import NormConfig, RunConfig, make_config
from roboaux_lab.losses import NORMALISERS, Normaliser
from roboaux_lab.losses.combine import combine_aux

F64 = torch.float64


def t(x: object) -> Tensor:
    return torch.tensor(x, dtype=F64)


def cfg_of(**overrides: Any) -> RunConfig:
    """make_config with keyword names using __ for dots (norm__name)."""
    return make_config(overrides={k.replace("__", "."): v for k, v in overrides.items()})


def from_cfg(name: str, cfg: RunConfig) -> Normaliser:
    """As the agent builds it: the norm section and the one fidelity switch a normaliser reads."""
    return NORMALISERS.get(name)(cfg.norm, legacy_initial_norm_shared=cfg.fidelity.legacy_initial_norm_shared)


def combine(raw: dict[str, Tensor], n: Normaliser, cfg: RunConfig) -> Tensor:
    return combine_aux(raw, n, weights=cfg.aux.weights, aux_ratio=cfg.norm.aux_ratio)


def build(name: str, **overrides: Any) -> Normaliser:
    return from_cfg(name, cfg_of(norm__name=name, **overrides))


# --- none -------------------------------------------------------------------------------------


def test_none_is_identity() -> None:
    n = build("none")
    loss = t([2.0, -3.0])
    assert n.main(loss) is loss
    assert n.aux(loss, "critic/tc") is loss
    grads = [t([[3.0, 4.0]]), t([[100.0]])]
    out = n.grads(grads)
    assert len(out) == 2 and all(a is b for a, b in zip(out, grads, strict=True))
    assert n.combine == "sum"
    assert n.needs_calibration is False
    assert n.state_dict() == {}


# --- continuous -------------------------------------------------------------------------------


def test_continuous_aux_value_is_about_one() -> None:
    n = build("continuous")
    # default eps 1e-5: 2 / (2 + 1e-5), -3 / (3 + 1e-5)
    out = n.aux(t([2.0, -3.0]), "actor/tc")
    assert_close(out, t([2 / (2 + 1e-5), -3 / (3 + 1e-5)]))
    assert_close(out.abs(), t([1.0, 1.0]), atol=1e-5, rtol=0)
    assert n.combine == "ratio"
    assert n.needs_calibration is False


@pytest.mark.parametrize("eps", [1e-5, 0.5])
def test_continuous_aux_gradient_is_grad_over_abs_loss(eps: float) -> None:
    n = build("continuous", norm__eps=eps)
    x = t([3.0, -2.0]).requires_grad_(True)
    loss = x**3  # L = [27, -8], dL/dx = [27, 12]
    (g,) = torch.autograd.grad(n.aux(loss, "critic/caus").sum(), x)
    assert_close(g, t([27 / (27 + eps), 12 / (8 + eps)]))


def test_continuous_eps_changes_value() -> None:
    # L = 1: 1 / (1 + eps)
    assert_close(build("continuous", norm__eps=1.0).aux(t([1.0]), "critic/tc"), t([0.5]))
    assert_close(build("continuous", norm__eps=0.25).main(t([1.0])), t([0.8]))


def test_continuous_main_only_with_main_losses() -> None:
    loss = t([4.0, -0.5])
    on = build("continuous", norm__main_losses=True)
    assert_close(on.main(loss), t([4 / (4 + 1e-5), -0.5 / (0.5 + 1e-5)]))
    # with aux losses to act on (without any, such a config is the none normaliser's job)
    off = build("continuous", norm__main_losses=False, aux__losses=["tc"])
    assert_close(off.main(loss), loss)
    # aux terms are normalised either way
    assert_close(off.aux(loss, "critic/tc"), on.aux(loss, "critic/tc"))
    x = t([2.0]).requires_grad_(True)
    (g_on,) = torch.autograd.grad(on.main(x * x).sum(), x)  # 2x / (x^2 + eps) = 4 / (4 + 1e-5)
    (g_off,) = torch.autograd.grad(off.main(x * x).sum(), x)  # 2x = 4
    assert_close(g_on, t([4 / (4 + 1e-5)]))
    assert_close(g_off, t([4.0]))


def test_continuous_leaves_grads_alone() -> None:
    grads = [t([[30.0, 40.0]])]
    assert_close(build("continuous").grads(grads)[0], grads[0])


# --- clip -------------------------------------------------------------------------------------


def test_clip_per_tensor() -> None:
    n = build("clip")  # clip_value 1, per_tensor
    assert n.combine == "ratio"
    g1 = t([[3.0, 4.0], [0.3, 0.4]])  # (S=2, 2): member norms 5 and 0.5
    g2 = t([[[0.0, 0.0], [0.0, 12.0]], [[0.0, 0.0], [0.0, 0.0]]])  # (S=2, 2, 2): norms 12 and 0
    out1, out2 = n.grads([g1, g2])
    # member 0: [3, 4] / 5 = [0.6, 0.8]; member 1 (norm 0.5 < 1) untouched
    assert_close(out1, t([[0.6, 0.8], [0.3, 0.4]]))
    # each tensor on its own: g2 member 0 norm 12 -> 1, independent of g1's scale
    assert_close(out2, t([[[0.0, 0.0], [0.0, 1.0]], [[0.0, 0.0], [0.0, 0.0]]]))
    # per-member norms after clipping
    assert_close(out1.norm(dim=1), t([1.0, 0.5]))


def test_clip_small_gradient_untouched() -> None:
    g = t([[0.1, -0.2, 0.2]])  # norm 0.3
    assert_close(build("clip").grads([g])[0], g)


def test_clip_members_are_independent() -> None:
    n = build("clip")
    small = t([[0.3, 0.4]])
    # member 1 alone vs member 1 next to a huge member 0: same result
    alone = n.grads([small])[0]
    packed = n.grads([torch.cat([t([[300.0, 400.0]]), small])])[0]
    assert_close(packed[1:], alone)
    assert_close(packed[0], t([0.6, 0.8]))


def test_clip_global() -> None:
    n = build("clip", norm__clip_mode="global")
    g1 = t([[3.0, 4.0], [0.03, 0.04]])  # S = 2
    g2 = t([[0.0, 12.0], [0.0, 0.12]])
    out1, out2 = n.grads([g1, g2])
    # member 0: joint norm sqrt(9 + 16 + 144) = 13 => both tensors / 13
    # member 1: joint norm 0.13 < 1 => untouched
    assert_close(out1, t([[3 / 13, 4 / 13], [0.03, 0.04]]))
    assert_close(out2, t([[0.0, 12 / 13], [0.0, 0.12]]))
    # per_tensor would have clipped g2 member 0 to [0, 1] and g1 member 0 to [0.6, 0.8]
    p1, p2 = build("clip").grads([g1, g2])
    assert_close(p2[0], t([0.0, 1.0]))
    assert not torch.allclose(p1, out1)


def test_clip_value_changes_result() -> None:
    g = t([[3.0, 4.0]])  # norm 5
    assert_close(build("clip", norm__clip_value=1.0).grads([g])[0], t([[0.6, 0.8]]))
    assert_close(build("clip", norm__clip_value=2.5).grads([g])[0], t([[1.5, 2.0]]))
    assert_close(build("clip", norm__clip_value=10.0).grads([g])[0], g)
    assert_close(build("clip", norm__clip_value=2.5, norm__clip_mode="global").grads([g])[0], t([[1.5, 2.0]]))


def test_clip_zero_gradient_stays_zero() -> None:
    out = build("clip").grads([torch.zeros(2, 3, dtype=F64)])[0]
    assert torch.isfinite(out).all() and (out == 0).all()


def test_clip_losses_raw() -> None:
    n = build("clip")
    loss = t([7.0])
    assert_close(n.main(loss), loss)
    assert_close(n.aux(loss, "critic/tc"), loss)


# --- initial ----------------------------------------------------------------------------------


def test_initial_divides_by_calibrated_constant() -> None:
    n = build("initial")
    assert n.needs_calibration is True
    assert n.combine == "sum"
    n.calibrate({"critic/caus": t([2.0, -4.0]), "actor/caus": t([8.0, 8.0])})
    # L / (|L0| + 1e-12)
    assert_close(n.aux(t([1.0, 1.0]), "critic/caus"), t([1 / (2 + 1e-12), 1 / (4 + 1e-12)]))
    assert_close(n.aux(t([4.0, 2.0]), "actor/caus"), t([0.5, 0.25]))
    # the main losses are not normalised (the final "noac" version)
    assert_close(n.main(t([5.0])), t([5.0]))


def test_initial_epsilon_is_1e_minus_12() -> None:
    n = build("initial")
    n.calibrate({"critic/tc": t([0.0])})
    # 1 / (0 + 1e-12) = 1e12
    assert_close(n.aux(t([1.0]), "critic/tc"), t([1e12]))


def test_initial_constants_are_detached() -> None:
    n = build("initial")
    x = t([2.0]).requires_grad_(True)
    n.calibrate({"critic/tc": x * 1.0})
    y = t([3.0]).requires_grad_(True)
    (g,) = torch.autograd.grad(n.aux(y * y, "critic/tc").sum(), y)
    assert_close(g, t([6 / (2 + 1e-12)]))  # d(y^2)/dy / |L0| = 2*3 / 2


def test_initial_before_calibrate_raises() -> None:
    with pytest.raises(RuntimeError, match="calibrate"):
        build("initial").aux(t([1.0]), "critic/tc")


def test_initial_legacy_shared_uses_critic_constant() -> None:
    values = {"critic/caus": t([2.0]), "actor/caus": t([8.0])}
    shared = build("initial", fidelity__legacy_initial_norm_shared=True)
    shared.calibrate(values)
    # actor term divided by the critic's constant 2, not its own 8
    assert_close(shared.aux(t([4.0]), "actor/caus"), t([4 / (2 + 1e-12)]))
    assert_close(shared.aux(t([4.0]), "critic/caus"), t([4 / (2 + 1e-12)]))
    own = build("initial")
    own.calibrate(values)
    assert_close(own.aux(t([4.0]), "actor/caus"), t([0.5]))


def test_initial_legacy_shared_comes_with_code_profile() -> None:
    cfg = make_config(profile="code", overrides={"norm.name": "initial"})
    n = from_cfg("initial", cfg)
    n.calibrate({"critic/tc": t([2.0]), "actor/tc": t([8.0])})
    assert_close(n.aux(t([4.0]), "actor/tc"), t([4 / (2 + 1e-12)]))


def test_normalisers_take_their_config_section_alone() -> None:
    # no RunConfig: the norm section, and the fidelity switch passed explicitly
    clip = NORMALISERS.get("clip")(NormConfig(clip_value=0.5))
    assert_close(clip.grads([t([[3.0, 4.0]])])[0], t([[0.3, 0.4]]))
    cont = NORMALISERS.get("continuous")(NormConfig(eps=1.0, main_losses=False))
    assert_close(cont.aux(t([3.0]), "critic/tc"), t([0.75]))
    assert_close(cont.main(t([3.0])), t([3.0]))
    for shared, expected in ((True, 4 / (2 + 1e-12)), (False, 4 / (8 + 1e-12))):
        init = NORMALISERS.get("initial")(NormConfig(), legacy_initial_norm_shared=shared)
        init.calibrate({"critic/tc": t([2.0]), "actor/tc": t([8.0])})
        assert_close(init.aux(t([4.0]), "actor/tc"), t([expected]))


def test_initial_state_dict_round_trip() -> None:
    a = build("initial")
    a.calibrate({"critic/tc": t([2.0, 5.0]), "actor/tc": t([-4.0, 1.0])})
    b = build("initial")
    b.load_state_dict(a.state_dict())
    for key in ("critic/tc", "actor/tc"):
        assert_close(b.aux(t([1.0, 1.0]), key), a.aux(t([1.0, 1.0]), key))
    assert_close(b.aux(t([1.0, 1.0]), "actor/tc"), t([1 / (4 + 1e-12), 1 / (1 + 1e-12)]))
    # a fresh normaliser's state is empty and loading it brings back the "uncalibrated" error
    c = build("initial")
    c.load_state_dict(build("initial").state_dict())
    with pytest.raises(RuntimeError):
        c.aux(t([1.0]), "critic/tc")


def test_stateless_normalisers_state_dict() -> None:
    for name in ("none", "clip", "continuous"):
        n = build(name)
        assert n.needs_calibration is False
        n.calibrate({"critic/tc": t([1.0])})  # a no-op
        assert n.state_dict() == {}
        n.load_state_dict({})


# --- combine_aux ------------------------------------------------------------------------------


def _norm_and_cfg(norm: str, **overrides: Any) -> tuple[Normaliser, RunConfig]:
    cfg = cfg_of(norm__name=norm, aux__losses=["tc", "caus"], **overrides)
    return from_cfg(norm, cfg), cfg


RAW = {"critic/tc": t([2.0, 1.0]), "critic/caus": t([4.0, 3.0])}


def test_combine_ratio_is_aux_ratio_times_mean() -> None:
    # clip combines by ratio with raw terms: 0.5 * (2 + 4) / 2 = 1.5, 0.5 * (1 + 3) / 2 = 1
    n, cfg = _norm_and_cfg("clip")
    assert_close(combine(RAW, n, cfg), t([1.5, 1.0]))


def test_combine_sum_is_plain_sum() -> None:
    n, cfg = _norm_and_cfg("none")
    assert_close(combine(RAW, n, cfg), t([6.0, 4.0]))


def test_combine_weights_multiply_a_term() -> None:
    # tc weight 3: sum (3*2 + 4, 3*1 + 3) = (10, 6); ratio 0.5 * (10, 6) / 2 = (2.5, 1.5)
    n, cfg = _norm_and_cfg("none", aux__weights={"tc": 3.0})
    assert_close(combine(RAW, n, cfg), t([10.0, 6.0]))
    n, cfg = _norm_and_cfg("clip", aux__weights={"temporal_coherence": 3.0})  # alias key
    assert_close(combine(RAW, n, cfg), t([2.5, 1.5]))
    # weight 0 removes the term from the sum but still counts in the mean's n
    n, cfg = _norm_and_cfg("clip", aux__weights={"caus": 0.0})
    assert_close(combine(RAW, n, cfg), t([0.5, 0.25]))


def test_combine_aux_ratio_changes_value() -> None:
    n, cfg = _norm_and_cfg("clip", norm__aux_ratio=1.0)
    assert_close(combine(RAW, n, cfg), t([3.0, 2.0]))
    n, cfg = _norm_and_cfg("continuous", norm__aux_ratio=2.0)
    eps = 1e-5
    # each term normalised to ~1, then 2 * mean
    assert_close(
        combine(RAW, n, cfg),
        t([2 * (2 / (2 + eps) + 4 / (4 + eps)) / 2, 2 * (1 / (1 + eps) + 3 / (3 + eps)) / 2]),
    )
    # aux_ratio plays no role in sum mode
    n, cfg = _norm_and_cfg("none", norm__aux_ratio=7.0)
    assert_close(combine(RAW, n, cfg), t([6.0, 4.0]))


def test_combine_applies_the_normaliser_per_term() -> None:
    # initial: each term over its own constant, plain sum: 2/2 + 4/8 = 1.5; 1/2 + 3/8 = 0.875
    n, cfg = _norm_and_cfg("initial")
    n.calibrate({"critic/tc": t([2.0, 2.0]), "critic/caus": t([8.0, 8.0])})
    assert_close(combine(RAW, n, cfg), t([1.0 + 0.5, 0.5 + 0.375]))


def test_combine_single_term() -> None:
    n, cfg = _norm_and_cfg("clip")
    # 0.5 * 2 / 1
    assert_close(combine({"actor/tc": t([2.0])}, n, cfg), t([1.0]))


# --- slopes: what the hand-written backward passes scale by ------------------------------------


def test_slope_of_is_the_derivative_of_a_scalar_map() -> None:
    from roboaux_lab.losses.normalisers.base import slope_of

    d = slope_of(lambda v: v / (v.detach().abs() + 1.0), t([2.0, -4.0]))
    assert_close(d, t([1 / 3, 1 / 5]))
    assert slope_of(lambda v: v, t([2.0])) == 1.0  # the identity needs no graph


@pytest.mark.parametrize("name", ["none", "clip", "initial", "continuous"])
@pytest.mark.parametrize("main_losses", [True, False])
def test_each_normalisers_slopes_are_the_derivatives_of_its_maps(name: str, main_losses: bool) -> None:
    from roboaux_lab.losses.normalisers.base import slope_of

    n = build(name, norm__main_losses=main_losses, norm__eps=0.5)
    loss = t([2.0, -4.0])
    if n.needs_calibration:
        n.calibrate({"critic/caus": t([0.5, 4.0]), "actor/caus": t([2.0, 8.0])})
    for key in ("critic/caus", "actor/caus"):
        expected = slope_of(lambda v, key=key: n.aux(v, key), loss)  # type: ignore[misc]
        assert_close(
            torch.as_tensor(n.aux_slope(loss, key), dtype=F64).expand(2),
            torch.as_tensor(expected, dtype=F64).expand(2),
        )
    expected_main = slope_of(n.main, loss)
    assert_close(
        torch.as_tensor(n.main_slope(loss), dtype=F64).expand(2),
        torch.as_tensor(expected_main, dtype=F64).expand(2),
    )
    if name == "continuous":  # by hand: 1 / (|L| + eps)
        assert_close(n.aux_slope(loss, "critic/caus"), t([1 / 2.5, 1 / 4.5]))


def test_stacked_slopes_weigh_and_average_like_combine_aux_by_hand() -> None:
    from roboaux_lab.losses.combine import stacked_slopes, term_weights

    cfg = cfg_of(
        norm__name="continuous",
        norm__aux_ratio=0.5,
        norm__eps=0.5,
        aux__losses=["caus", "tc"],
        aux__weights={"tc": 3.0},
    )
    n = from_cfg("continuous", cfg)
    w = term_weights(["caus", "tc"], n, weights=cfg.aux.weights, aux_ratio=cfg.norm.aux_ratio).to(F64)
    slopes = stacked_slopes(t([[[2.0]], [[-1.0]]]), ["caus", "tc"], ["critic"], n, w)
    # ratio: 0.5 * (N(caus) + 3 N(tc)) / 2, N' = 1 / (|L| + 0.5)
    assert_close(slopes[:, 0, 0], t([0.25 / 2.5, 0.75 / 1.5]))


@pytest.mark.parametrize("name", ["none", "clip", "initial", "continuous"])
def test_stacked_slopes_are_the_gradients_of_combine_aux(name: str) -> None:
    from roboaux_lab.losses.combine import stacked_slopes, term_weights

    cfg = cfg_of(norm__name=name, norm__eps=0.5, aux__losses=["caus", "tc"], aux__weights={"tc": 3.0})
    n = from_cfg(name, cfg)
    values = t([[[2.0, -1.0], [0.5, 4.0]], [[-3.0, 1.5], [0.25, 8.0]]])  # (loss, owner, member)
    names, owners = ["caus", "tc"], ["actor", "critic"]
    raw = {f"{o}/{m}": values[i, j] for i, m in enumerate(names) for j, o in enumerate(owners)}
    if n.needs_calibration:
        n.calibrate({k: v * 2 for k, v in raw.items()})
    stacked = stacked_slopes(
        values,
        names,
        owners,
        n,
        term_weights(names, n, weights=cfg.aux.weights, aux_ratio=cfg.norm.aux_ratio).to(F64),
    )
    for j, o in enumerate(owners):
        leaves = {k: v.clone().requires_grad_() for k, v in raw.items() if k.startswith(o + "/")}
        grads = torch.autograd.grad(combine(leaves, n, cfg).sum(), list(leaves.values()))
        for g, key in zip(grads, leaves, strict=True):
            assert_close(stacked[names.index(key.split("/")[1]), j], g)
