"""The aux loss formulas against hand-computed values (thesis section 4.1; house style 9.8).

Notation: m(x) = sum_i x_i^2 / dim(x) (the *mean* of squares), sim(x) = exp(-lam m(x)), lam = 10.
Every tensor is float64 and tiny, so each expected value is written out by hand in a comment.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest
import torch
from torch import Tensor
from torch.testing import assert_close

from roboaux_lab.losses import functional as F
from roboaux_lab.losses.functional import (
    causality,
    continuous_normalise,
    magnitude,
    prediction,
    proportionality,
    repeatability,
    similarity,
    temporal_coherence,
)

F64 = torch.float64
E = math.exp


def t(x: object) -> Tensor:
    return torch.tensor(x, dtype=F64)


def scalar(x: float) -> Tensor:
    return torch.tensor(x, dtype=F64)


# --- magnitude and similarity -----------------------------------------------------------------


def test_magnitude_is_mean_of_squares_not_sum() -> None:
    # m([3, 4]) = (9 + 16) / 2 = 12.5; the thesis' ||x||^2 would be 25
    assert_close(magnitude(t([[3.0, 4.0]])), t([12.5]))


def test_magnitude_per_sample_over_last_axis() -> None:
    # rows: (1+1)/2 = 1, 0, (4+0)/2 = 2
    assert_close(magnitude(t([[1.0, 1.0], [0.0, 0.0], [2.0, 0.0]])), t([1.0, 0.0, 2.0]))


def test_magnitude_keeps_leading_member_axis() -> None:
    x = t([[[1.0, 1.0]], [[2.0, 0.0]]])  # (S=2, B=1, D=2)
    assert_close(magnitude(x), t([[1.0], [2.0]]))


def test_similarity_values_and_lam() -> None:
    x = t([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0]])  # m = 0, 1, 0.5
    # sim = e^0, e^{-10*1}, e^{-10*0.5}
    assert_close(similarity(x), t([1.0, E(-10.0), E(-5.0)]))
    # lam = 1: e^0, e^{-1}, e^{-0.5}
    assert_close(similarity(x, lam=1.0), t([1.0, E(-1.0), E(-0.5)]))


# --- temporal coherence -----------------------------------------------------------------------


def test_tc_house_style_example() -> None:
    z0, z1, a = torch.zeros(1, 2, dtype=F64), torch.ones(1, 2, dtype=F64), torch.zeros(1, 2, dtype=F64)
    # m(dz) = 1, m(a) = 0 => tc = e^{-10*1}*0 + e^{0}*1 = 1
    assert_close(temporal_coherence(z0, z1, a), scalar(1.0))


def test_tc_identical_states_and_zero_action_is_zero() -> None:
    z = t([[0.3, -0.7]])
    # dz = 0, a = 0 => e^0*0 + e^0*0 = 0
    assert_close(temporal_coherence(z, z.clone(), t([[0.0]])), scalar(0.0))


def test_tc_identical_states_with_action() -> None:
    z = t([[0.3, -0.7]])
    # m(dz) = 0, m(a) = (1+1)/2 = 1 => e^0*1 + e^{-10}*0 = 1
    assert_close(temporal_coherence(z, z.clone(), t([[1.0, -1.0]])), scalar(1.0))


def test_tc_both_terms() -> None:
    # m(dz) = 1, m(a) = 1 => e^{-10}*1 + e^{-10}*1 = 2 e^{-10}
    v = temporal_coherence(t([[0.0, 0.0]]), t([[1.0, 1.0]]), t([[1.0, 1.0]]))
    assert_close(v, scalar(2 * E(-10.0)))


def test_tc_batch_of_three_is_mean() -> None:
    z0 = torch.zeros(3, 2, dtype=F64)
    z1 = t([[1.0, 1.0], [0.0, 0.0], [1.0, 1.0]])
    a = t([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]])
    # per sample: 1 (as above), 0 (nothing moves), 2e^{-10} (both terms); mean over B = 3
    assert_close(temporal_coherence(z0, z1, a), scalar((1.0 + 0.0 + 2 * E(-10.0)) / 3))


def test_tc_lam_changes_value() -> None:
    z0, z1, a = t([[0.0, 0.0]]), t([[1.0, 1.0]]), t([[0.5, 0.5]])  # m(dz) = 1, m(a) = 0.25
    # lam = 10: e^{-10}*0.25 + e^{-2.5}*1 ; lam = 1: e^{-1}*0.25 + e^{-0.25}*1
    assert_close(temporal_coherence(z0, z1, a, lam=10.0), scalar(0.25 * E(-10) + E(-2.5)))
    assert_close(temporal_coherence(z0, z1, a, lam=1.0), scalar(0.25 * E(-1) + E(-0.25)))


# --- proportionality --------------------------------------------------------------------------


def _prop1(dzj: list[float], dzk: list[float], aj: list[float], ak: list[float], **kw: object) -> Tensor:
    """One pair with z0 = 0 for both transitions, so z1 = dz."""
    zero = torch.zeros(1, len(dzj), dtype=F64)
    return proportionality(zero, t([dzj]), t([aj]), zero, t([dzk]), t([ak]), **kw)  # type: ignore[arg-type]


def test_prop_squared_magnitude_difference() -> None:
    # m(dz_j) = 1, m(dz_k) = (4+4)/2 = 4, a_k = a_j => (4 - 1)^2 * e^0 = 9
    assert_close(_prop1([1.0, 1.0], [2.0, 2.0], [0.0], [0.0]), scalar(9.0))


def test_prop_equal_magnitudes_give_zero_whatever_the_direction() -> None:
    # dz_j = [1, 0], dz_k = [0, -1]: m = 0.5 both => 0
    assert_close(_prop1([1.0, 0.0], [0.0, -1.0], [0.0], [0.0]), scalar(0.0))


def test_prop_uses_similarity_of_action_difference() -> None:
    # equal, non-zero actions: sim(m(a_k - a_j)) = sim(0) = 1 => 9 * 1 = 9
    assert_close(_prop1([1.0, 1.0], [2.0, 2.0], [1.0, 1.0], [1.0, 1.0]), scalar(9.0))
    # a_j = [1, 0], a_k = [0, 1]: m(a_k) - m(a_j) = 0 but m(a_k - a_j) = (1+1)/2 = 1
    # => 9 * e^{-10}  (a similarity of the magnitude difference would give 9)
    assert_close(_prop1([1.0, 1.0], [2.0, 2.0], [1.0, 0.0], [0.0, 1.0]), scalar(9 * E(-10.0)))


def test_prop_lam_changes_value() -> None:
    # m(a_k - a_j) = 0.25 => 9 e^{-10*0.25} vs 9 e^{-0.25}
    assert_close(_prop1([1.0], [2.0], [0.0], [0.5]), scalar(9 * E(-2.5)))
    assert_close(_prop1([1.0], [2.0], [0.0], [0.5], lam=1.0), scalar(9 * E(-0.25)))


def _prop_batch() -> tuple[Tensor, ...]:
    # B = 3, D = 1, A = 1, z0 = 0 everywhere
    z0 = torch.zeros(3, 1, dtype=F64)
    z1j = t([[1.0], [1.0], [0.0]])  # m(dz_j) = 1, 1, 0
    z1k = t([[2.0], [1.0], [1.0]])  # m(dz_k) = 4, 1, 1
    a = torch.zeros(3, 1, dtype=F64)
    return z0, z1j, a, z0.clone(), z1k, a.clone()
    # per pair: (4-1)^2 = 9, 0, (1-0)^2 = 1


def test_prop_batch_of_three_is_mean() -> None:
    assert_close(proportionality(*_prop_batch()), scalar((9.0 + 0.0 + 1.0) / 3))


def test_prop_mask_excludes_pairs() -> None:
    b = _prop_batch()
    # pairs 0 and 2 valid: (9 + 1) / 2 = 5
    assert_close(proportionality(*b, mask=t([1.0, 0.0, 1.0])), scalar(5.0))
    assert_close(proportionality(*b, mask=torch.tensor([True, False, True])), scalar(5.0))
    # only pair 0: 9
    assert_close(proportionality(*b, mask=t([1.0, 0.0, 0.0])), scalar(9.0))
    # all masked: 0 (not nan)
    assert_close(proportionality(*b, mask=t([0.0, 0.0, 0.0])), scalar(0.0))
    # all valid = no mask
    assert_close(proportionality(*b, mask=t([1.0, 1.0, 1.0])), proportionality(*b))


def test_prop_masked_pair_changes_nothing() -> None:
    z0j, z1j, aj, z0k, z1k, ak = _prop_batch()
    mask = t([1.0, 0.0, 1.0])
    z1k_changed = z1k.clone()
    z1k_changed[1] = 100.0  # only the masked pair
    ref = proportionality(z0j, z1j, aj, z0k, z1k, ak, mask=mask)
    assert_close(proportionality(z0j, z1j, aj, z0k, z1k_changed, ak, mask=mask), ref)
    # ...while without the mask the change shows
    unmasked = proportionality(z0j, z1j, aj, z0k, z1k_changed, ak)
    assert not torch.allclose(unmasked, proportionality(*_prop_batch()))


# --- causality --------------------------------------------------------------------------------


def test_caus_equal_states_and_actions() -> None:
    z, a = t([[0.0, 0.0]]), t([[0.5]])
    # sim(0) * sim(0) * (2 - 0)^2 = 4
    assert_close(causality(z, a, t([0.0]), z.clone(), a.clone(), t([2.0])), scalar(4.0))


def test_caus_identical_rewards_give_zero() -> None:
    z, a = t([[0.0, 0.0]]), t([[0.5]])
    assert_close(causality(z, a, t([1.5]), z.clone(), a.clone(), t([1.5])), scalar(0.0))


def test_caus_state_and_action_similarity() -> None:
    zj, zk = t([[0.0, 0.0]]), t([[1.0, 1.0]])  # m(z_k - z_j) = 1
    aj, ak = t([[1.0, 0.0]]), t([[0.0, 0.0]])  # m(a_k - a_j) = 0.5
    rj, rk = t([1.0]), t([3.0])  # (r_k - r_j)^2 = 4
    # e^{-10*1} * e^{-10*0.5} * 4
    assert_close(causality(zj, aj, rj, zk, ak, rk), scalar(4 * E(-10.0) * E(-5.0)))
    # lam = 1: e^{-1} * e^{-0.5} * 4
    assert_close(causality(zj, aj, rj, zk, ak, rk, lam=1.0), scalar(4 * E(-1.0) * E(-0.5)))


def _caus_batch() -> tuple[Tensor, ...]:
    # B = 3, D = 1, A = 1; states and actions equal => each pair weighs (r_k - r_j)^2
    z, a = torch.zeros(3, 1, dtype=F64), torch.zeros(3, 1, dtype=F64)
    return z, a, t([0.0, 0.0, 0.0]), z.clone(), a.clone(), t([1.0, 2.0, 3.0])  # 1, 4, 9


def test_caus_batch_of_three_is_mean() -> None:
    assert_close(causality(*_caus_batch()), scalar((1.0 + 4.0 + 9.0) / 3))


def test_caus_r_as_column_equals_r_as_vector() -> None:
    zj, aj, rj, zk, ak, rk = _caus_batch()
    col = causality(zj, aj, rj.unsqueeze(-1), zk, ak, rk.unsqueeze(-1))  # (B, 1)
    assert col.shape == ()
    assert_close(col, scalar(14.0 / 3))
    # mixed forms too
    assert_close(causality(zj, aj, rj, zk, ak, rk.unsqueeze(-1)), scalar(14.0 / 3))


def test_caus_batch_of_one_r_column() -> None:
    z, a = t([[0.0]]), t([[0.0]])
    # B = 1, r given as (1, 1) or (1,): (2 - 0)^2 = 4
    assert_close(causality(z, a, t([[0.0]]), z, a, t([[2.0]])), scalar(4.0))
    assert_close(causality(z, a, t([0.0]), z, a, t([2.0])), scalar(4.0))


def test_caus_mask() -> None:
    b = _caus_batch()
    # pairs 0, 2: (1 + 9) / 2 = 5; all masked: 0
    assert_close(causality(*b, mask=t([1.0, 0.0, 1.0])), scalar(5.0))
    assert_close(causality(*b, mask=t([0.0, 0.0, 0.0])), scalar(0.0))
    zj, aj, rj, zk, ak, rk = b
    rk2 = rk.clone()
    rk2[1] = 1000.0  # the masked pair's reward changes nothing
    assert_close(causality(zj, aj, rj, zk, ak, rk2, mask=t([1.0, 0.0, 1.0])), scalar(5.0))


def test_caus_stacked_rewards_as_column() -> None:
    # (S=2, B=3): member 0 as _caus_batch (mean 14/3), member 1 with r_k = 0 (mean 0)
    zj, aj, rj, zk, ak, rk = (torch.stack([x, x]) for x in _caus_batch())
    rk = rk.clone()
    rk[1] = 0.0
    expected = t([14.0 / 3, 0.0])
    assert_close(causality(zj, aj, rj, zk, ak, rk), expected)
    assert_close(causality(zj, aj, rj.unsqueeze(-1), zk, ak, rk.unsqueeze(-1)), expected)


def test_caus_stacked_batch_of_one_members_do_not_mix() -> None:
    # Stacked rewards (S, B) with B = 1 have shape (S, 1), the same as the (B, 1) column form of
    # an unstacked batch; taking one for the other broadcast members into an (S, S) matrix
    # (a bug found by this test). Member 0: (1 - 0)^2 = 1, member 1: (2 - 0)^2 = 4.
    z, a = torch.zeros(2, 1, 1, dtype=F64), torch.zeros(2, 1, 1, dtype=F64)
    rj, rk = t([[0.0], [0.0]]), t([[1.0], [2.0]])  # (S=2, B=1)
    assert_close(causality(z, a, rj, z.clone(), a.clone(), rk), t([1.0, 4.0]))


# --- repeatability ----------------------------------------------------------------------------


def _rep1(
    z0j: list[float],
    dzj: list[float],
    z0k: list[float],
    dzk: list[float],
    aj: list[float],
    ak: list[float],
    **kw: object,
) -> Tensor:
    j0, k0 = t([z0j]), t([z0k])
    return repeatability(j0, j0 + t([dzj]), t([aj]), k0, k0 + t([dzk]), t([ak]), **kw)  # type: ignore[arg-type]


def test_repeat_equal_state_changes_give_zero_loss() -> None:
    # same state, same action, same change: m(dz_k - dz_j) = m(0) = 0 => 0
    # (the thesis' similarity exp(-10 m(0)) = 1 would give 1 here)
    assert_close(_rep1([0.5, 0.5], [1.0, 1.0], [0.5, 0.5], [1.0, 1.0], [0.3], [0.3]), scalar(0.0))


def test_repeat_is_a_distance() -> None:
    # dz_j = [1, 1], dz_k = [-1, -1]: m([-2, -2]) = 4, sim(0) = sim(0) = 1 => 4
    assert_close(_rep1([0.0, 0.0], [1.0, 1.0], [0.0, 0.0], [-1.0, -1.0], [0.0], [0.0]), scalar(4.0))


def test_repeat_state_similarity_uses_z_k_minus_z_j() -> None:
    # z_k - z_j = [1, 1]: m = 1; dz as above: 4 * e^{-10}
    assert_close(_rep1([0.0, 0.0], [1.0, 1.0], [1.0, 1.0], [-1.0, -1.0], [0.0], [0.0]), scalar(4 * E(-10.0)))


def test_repeat_action_similarity_of_difference() -> None:
    # a_j = [1, 0], a_k = [0, 1]: m(a_k - a_j) = 1 => 4 * e^{-10}; equal non-zero actions => 4
    assert_close(_rep1([0.0], [1.0], [0.0], [-1.0], [1.0, 0.0], [0.0, 1.0]), scalar(4 * E(-10.0)))
    assert_close(_rep1([0.0], [1.0], [0.0], [-1.0], [1.0, 1.0], [1.0, 1.0]), scalar(4.0))


def test_repeat_lam_changes_value() -> None:
    # z_k - z_j = [0.5]: m = 0.25; m(dz_k - dz_j) = m([-2]) = 4 => 4 e^{-2.5} vs 4 e^{-0.25}
    assert_close(_rep1([0.0], [1.0], [0.5], [-1.0], [0.0], [0.0]), scalar(4 * E(-2.5)))
    assert_close(_rep1([0.0], [1.0], [0.5], [-1.0], [0.0], [0.0], lam=1.0), scalar(4 * E(-0.25)))


def _rep_batch() -> tuple[Tensor, ...]:
    # B = 3, D = 1, z0 = 0, equal actions; dz_j = 1, 1, 0 and dz_k = 1, -1, 2 => 0, 4, 4
    z0 = torch.zeros(3, 1, dtype=F64)
    a = torch.zeros(3, 1, dtype=F64)
    return z0, t([[1.0], [1.0], [0.0]]), a, z0.clone(), t([[1.0], [-1.0], [2.0]]), a.clone()


def test_repeat_batch_of_three_and_mask() -> None:
    b = _rep_batch()
    assert_close(repeatability(*b), scalar(8.0 / 3))
    assert_close(repeatability(*b, mask=t([1.0, 1.0, 0.0])), scalar(2.0))  # (0 + 4) / 2
    assert_close(repeatability(*b, mask=t([1.0, 0.0, 0.0])), scalar(0.0))  # only the equal pair
    assert_close(repeatability(*b, mask=t([0.0, 0.0, 0.0])), scalar(0.0))


# --- prediction -------------------------------------------------------------------------------


def test_prediction_is_half_sum_over_batch_and_dims() -> None:
    target = t([[1.0, 2.0], [3.0, 4.0]])
    # 1/2 (1 + 4 + 9 + 16) = 15; a mean would give 3.75
    assert_close(prediction(torch.zeros(2, 2, dtype=F64), target), scalar(15.0))


def test_prediction_perfect_is_zero_and_sign_free() -> None:
    target = t([[1.0, -2.0]])
    assert_close(prediction(target.clone(), target), scalar(0.0))
    # (1 - 2)^2 + (-2 - -4)^2 = 1 + 4 => 2.5, same if pred and target swap
    assert_close(prediction(t([[2.0, -4.0]]), target), scalar(2.5))
    assert_close(prediction(target, t([[2.0, -4.0]])), scalar(2.5))


def test_prediction_grows_with_batch_size() -> None:
    pred, target = t([[0.0]]), t([[2.0]])  # 1/2 * 4 = 2
    assert_close(prediction(pred, target), scalar(2.0))
    # three copies of the same sample: 3 * 2 = 6 (a sum, so the batch size scales it)
    assert_close(prediction(pred.repeat(3, 1), target.repeat(3, 1)), scalar(6.0))


def test_prediction_stacked() -> None:
    pred = torch.zeros(2, 1, 2, dtype=F64)
    target = t([[[1.0, 1.0]], [[2.0, 0.0]]])
    # member 0: 1/2 (1 + 1) = 1; member 1: 1/2 * 4 = 2
    assert_close(prediction(pred, target), t([1.0, 2.0]))


# --- leading member axis ----------------------------------------------------------------------

LossFn = Callable[..., Tensor]


def _random_args(name: str, s: int, b: int, gen: torch.Generator) -> tuple[Tensor, ...]:
    def r(*shape: int) -> Tensor:
        return torch.randn(*shape, generator=gen, dtype=F64) * 0.3

    d, a = 3, 2
    if name == "tc":
        return r(s, b, d), r(s, b, d), r(s, b, a)
    if name == "caus":
        return r(s, b, d), r(s, b, a), r(s, b), r(s, b, d), r(s, b, a), r(s, b)
    if name == "predict":
        return r(s, b, d), r(s, b, d)
    return r(s, b, d), r(s, b, d), r(s, b, a), r(s, b, d), r(s, b, d), r(s, b, a)


FNS: dict[str, LossFn] = {
    "tc": temporal_coherence,
    "prop": proportionality,
    "caus": causality,
    "repeat": repeatability,
    "predict": prediction,
}


STACKED_CASES = [(n, b) for n in sorted(FNS) for b in (1, 3)]


@pytest.mark.parametrize(("name", "b"), STACKED_CASES)
def test_stacked_equals_per_member(name: str, b: int) -> None:
    s = 3
    args = _random_args(name, s, b, torch.Generator().manual_seed(1))
    out = FNS[name](*args)
    assert out.shape == (s,)
    per_member = torch.stack([FNS[name](*(x[i] for x in args)) for i in range(s)])
    assert_close(out, per_member)
    assert per_member[0].shape == ()


@pytest.mark.parametrize("name", ["prop", "caus", "repeat"])
def test_stacked_mask_per_member(name: str) -> None:
    s, b = 2, 3
    args = _random_args(name, s, b, torch.Generator().manual_seed(2))
    mask = torch.tensor([[True, False, True], [False, False, False]])
    out = FNS[name](*args, mask=mask)
    expected = torch.stack([FNS[name](*(x[i] for x in args), mask=mask[i]) for i in range(s)])
    assert_close(out, expected)
    assert out[1].item() == 0.0  # member 1 has no valid pair
    assert out[0].item() != 0.0


# --- continuous normalisation -----------------------------------------------------------------


def test_continuous_normalise_value() -> None:
    # 2 / (2 + 1e-5), -3 / (3 + 1e-5): about +-1
    assert_close(continuous_normalise(t([2.0, -3.0])), t([2 / (2 + 1e-5), -3 / (3 + 1e-5)]))
    # zero loss gives 0, not nan
    assert_close(continuous_normalise(scalar(0.0)), scalar(0.0))


def test_continuous_normalise_eps_matters() -> None:
    # L = 1: 1 / (1 + 1) = 0.5 with eps = 1; 1 / (1 + 1e-5) by default
    assert_close(continuous_normalise(scalar(1.0), eps=1.0), scalar(0.5))
    assert_close(continuous_normalise(scalar(1.0)), scalar(1 / (1 + 1e-5)))


@pytest.mark.parametrize("eps", [1e-5, 1.0])
def test_continuous_normalise_gradient(eps: float) -> None:
    x = t([3.0, -2.0]).requires_grad_(True)
    loss = x**3  # L = [27, -8], dL/dx = 3x^2 = [27, 12]
    (g,) = torch.autograd.grad(continuous_normalise(loss, eps).sum(), x)
    # |L| is a constant (stop-gradient): grad = [27 / (27 + eps), 12 / (8 + eps)]
    # (differentiating through |L| too would give eps / (|L| + eps)^2 * dL/dx instead)
    assert_close(g, t([27 / (27 + eps), 12 / (8 + eps)]))


# --- the analytic gradients of ddpg.backprop = manual, against autograd in float64 -------------


def _pair_inputs(seed: int, lead: tuple[int, ...] = (2,), b: int = 6, d: int = 4) -> list[Tensor]:
    g = torch.Generator().manual_seed(seed)
    return (
        [torch.randn(*lead, b, d, generator=g, dtype=F64) * 0.3 for _ in range(4)]
        + [torch.randn(*lead, b, 3, generator=g, dtype=F64).tanh() * 0.3 for _ in range(2)]
        + [torch.randn(*lead, b, generator=g, dtype=F64) for _ in range(2)]
    )


def _analytic(
    coefs_of: list[Callable[..., object]], zs: dict[str, Tensor], rest: dict, into_buffer: bool
) -> tuple[Tensor, dict[str, Tensor]]:  # type: ignore[type-arg]
    """Summed loss and dL/dz as the trainer computes them: PairTerms, coefficients, z_grads."""
    from roboaux_lab.losses import functional as f

    t = f.PairTerms(zs["z0"], zs.get("z1"), zs.get("zk"), zs.get("zk1"), **rest)
    total: f.Coefs = {}
    value = torch.zeros(2, dtype=F64)
    for coefs in coefs_of:
        v, c = coefs(t)  # type: ignore[operator]
        value = value + v
        f.add_coefs(total, c)
    if not into_buffer:
        return value, f.z_grads(t, total)
    buf = torch.full((2, 6 * len(zs), 4), float("nan"), dtype=F64)  # NaN: unwritten slices show
    out = {z: buf[:, i * 6 : (i + 1) * 6] for i, z in enumerate(zs)}
    f.z_grads(t, total, out)
    return value, out


CASES = {  # name: (value functions of (z0, z1, zk, zk1), coefficient functions, the z they read)
    "tc": (
        lambda z, a, m: F.temporal_coherence(z[0], z[1], a[0], 3.0),
        ["temporal_coherence_coefs"],
        ["z0", "z1"],
    ),
    "prop": (
        lambda z, a, m: F.proportionality(z[0], z[1], a[0], z[2], z[3], a[1], 3.0, m),
        ["proportionality_coefs"],
        ["z0", "z1", "zk", "zk1"],
    ),
    "caus": (
        lambda z, a, m: F.causality(z[0], a[0], a[2], z[2], a[1], a[3], 3.0, m),
        ["causality_coefs"],
        ["z0", "zk"],
    ),
    "repeat": (
        lambda z, a, m: F.repeatability(z[0], z[1], a[0], z[2], z[3], a[1], 3.0, m),
        ["repeatability_coefs"],
        ["z0", "z1", "zk", "zk1"],
    ),
}


@pytest.mark.parametrize("into_buffer", [False, True])
@pytest.mark.parametrize("masked", [False, True])
@pytest.mark.parametrize(
    "losses", [["tc"], ["prop"], ["caus"], ["repeat"], ["tc", "prop", "caus", "repeat"], ["caus", "tc"]]
)
def test_analytic_gradients_equal_autograd(losses: list[str], masked: bool, into_buffer: bool) -> None:
    z0j, z1j, z0k, z1k, aj, ak, rj, rk = _pair_inputs(0)
    mask = (torch.arange(6) % 3 != 0).expand(2, 6) if masked else None
    reads = sorted({z for n in losses for z in CASES[n][2]}, key=["z0", "z1", "zk", "zk1"].index)
    all_z = {"z0": z0j, "z1": z1j, "zk": z0k, "zk1": z1k}
    leaves = {z: all_z[z].clone().requires_grad_() for z in reads}
    zl = [leaves.get(z, all_z[z]) for z in ("z0", "z1", "zk", "zk1")]
    ref_value = sum(CASES[n][0](zl, (aj, ak, rj, rk), mask) for n in losses)
    ref = dict(zip(leaves, torch.autograd.grad(ref_value.sum(), list(leaves.values())), strict=True))
    coefs = [getattr(F, c) for n in losses for c in CASES[n][1]]
    rest = {"a": aj, "ak": ak, "r": rj, "rk": rk, "lam": 3.0, "mask": mask}
    value, grads = _analytic(coefs, {z: all_z[z] for z in reads}, rest, into_buffer)
    assert_close(value, ref_value.detach())
    assert set(grads) == set(reads)
    for z in reads:
        assert ref[z].abs().max() > 0
        assert_close(grads[z], ref[z])


def test_analytic_gradient_of_a_fully_masked_batch_is_zero() -> None:
    z0j, _, z0k, _, aj, ak, rj, rk = _pair_inputs(1)
    rest = {"a": aj, "ak": ak, "r": rj, "rk": rk, "lam": 10.0, "mask": torch.zeros(2, 6, dtype=torch.bool)}
    value, grads = _analytic([F.causality_coefs], {"z0": z0j, "zk": z0k}, rest, into_buffer=False)
    assert torch.equal(value, torch.zeros(2, dtype=F64))
    assert not grads["z0"].any() and not grads["zk"].any()
