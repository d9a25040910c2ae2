"""The robotic auxiliary losses as pure functions (Chericì 2018, spec section 2).

Shapes are batch first: z (..., B, D), a (..., B, A), r (..., B) or (..., B, 1). Any leading axes
(the trainer's member axis) are kept: a loss on (B, D) inputs is a 0-d tensor, on (S, B, D)
inputs it is (S,). The formulas are the released code's, which differ from the thesis text:

* magnitude m(x) = sum_i x_i^2 / dim(x), the *mean* of squares over the feature axis (eq. 7-10
  write ||x||^2);
* similarity sim(x) = exp(-lam * m(x)), lam = 10;
* repeatability uses the distance m(dz_k - dz_j), as Jonschkowski did (eq. 10's similarity is a
  typo: minimising it would push the state changes apart).

``mask`` (..., B) optionally marks valid pairs (j, k); masked pairs do not count and a batch with
no valid pair gives 0.
"""

from __future__ import annotations

import torch
from torch import Tensor

from roboaux_lab.stacked import const


def magnitude(x: Tensor) -> Tensor:
    """m(x) = mean_i x_i^2 over the last (feature) axis: (..., B, D) -> (..., B)."""
    return (x * x).sum(-1) * const(1.0 / x.shape[-1], x)  # x * x: pow's backward costs more


def similarity(x: Tensor, lam: float = 10.0) -> Tensor:
    """sim(x) = exp(-lam * m(x)): (..., B, D) -> (..., B); 1 for x = 0, -> 0 as |x| grows."""
    return torch.exp((x * x).sum(-1) * const(-lam / x.shape[-1], x))


def _batch_mean(per_sample: Tensor, mask: Tensor | None) -> Tensor:
    if mask is None:
        return per_sample.sum(-1) * const(1.0 / per_sample.shape[-1], per_sample)
    m = mask.to(per_sample.dtype)
    return (per_sample * m).sum(-1) / m.sum(-1).clamp(min=1.0)


def _flat_r(r: Tensor, a: Tensor) -> Tensor:
    """(..., B, 1) -> (..., B); the action (..., B, A) tells the two forms apart (B may be 1)."""
    return r.squeeze(-1) if r.dim() == a.dim() else r


def temporal_coherence(z0: Tensor, z1: Tensor, a: Tensor, lam: float = 10.0) -> Tensor:
    """L_tc = mean_b[ sim(dz) * m(a) + exp(-lam * m(a)) * m(dz) ], dz = z(s_{t+1}) - z(s_t).

    State changes are small when actions are small and follow the action's magnitude.
    """
    dz = z1 - z0
    ma, mdz = magnitude(a), magnitude(dz)
    nl = const(-lam, dz)
    return _batch_mean(torch.exp(mdz * nl) * ma + torch.exp(ma * nl) * mdz, None)


def proportionality(
    z0_j: Tensor,
    z1_j: Tensor,
    a_j: Tensor,
    z0_k: Tensor,
    z1_k: Tensor,
    a_k: Tensor,
    lam: float = 10.0,
    mask: Tensor | None = None,
) -> Tensor:
    """L_prop = mean_b[ (m(dz_k) - m(dz_j))^2 * sim(a_k - a_j) ].

    Similar actions cause state changes of similar magnitude.
    """
    d = magnitude(z1_k - z0_k) - magnitude(z1_j - z0_j)
    diff = d * d
    return _batch_mean(diff * similarity(a_k - a_j, lam), mask)


def causality(
    z_j: Tensor,
    a_j: Tensor,
    r_j: Tensor,
    z_k: Tensor,
    a_k: Tensor,
    r_k: Tensor,
    lam: float = 10.0,
    mask: Tensor | None = None,
) -> Tensor:
    """L_caus = mean_b[ sim(z_k - z_j) * sim(a_k - a_j) * (r_k - r_j)^2 ].

    States where the same action gave different rewards must be told apart.
    """
    dr = _flat_r(r_k, a_k) - _flat_r(r_j, a_j)
    dr2 = dr * dr
    return _batch_mean(similarity(z_k - z_j, lam) * similarity(a_k - a_j, lam) * dr2, mask)


def repeatability(
    z0_j: Tensor,
    z1_j: Tensor,
    a_j: Tensor,
    z0_k: Tensor,
    z1_k: Tensor,
    a_k: Tensor,
    lam: float = 10.0,
    mask: Tensor | None = None,
) -> Tensor:
    """L_rep = mean_b[ m(dz_k - dz_j) * sim(z_k - z_j) * sim(a_k - a_j) ].

    The same action in similar states changes the state in the same way.
    """
    dist = magnitude((z1_k - z0_k) - (z1_j - z0_j))
    return _batch_mean(dist * similarity(z0_k - z0_j, lam) * similarity(a_k - a_j, lam), mask)


# --- analytic gradients (ddpg.backprop = manual) --------------------------------------------
# Each returns the loss and its gradient w.r.t. its z inputs, with m'(x) = 2x / D and
# sim'(x) = -lam sim(x) 2x / D; w_b = 1/B, or mask_b / max(sum_b mask_b, 1).


def _weights(per_sample: Tensor, mask: Tensor | None, scale: float) -> Tensor:
    """scale * w_b."""
    if mask is None:
        return const(scale / per_sample.shape[-1], per_sample)
    m = mask.to(per_sample.dtype)
    return m * (const(scale, per_sample) / m.sum(-1, keepdim=True).clamp(min=1.0))


def temporal_coherence_grad(
    z0: Tensor, z1: Tensor, a: Tensor, lam: float = 10.0
) -> tuple[Tensor, Tensor, Tensor]:
    """(L_tc, dL/dz0, dL/dz1): dL/d dz_b = (exp(-lam m(a)) - lam sim(dz) m(a)) 2 dz / (D B)."""
    dz = z1 - z0
    ma, mdz = magnitude(a), magnitude(dz)
    nl = const(-lam, dz)
    e_dz, e_a = torch.exp(mdz * nl), torch.exp(ma * nl)
    value = _batch_mean(e_dz * ma + e_a * mdz, None)
    # (e_a - lam e_dz m(a)) 2 / (D B)
    c = torch.addcmul(e_a, e_dz, ma, value=-lam) * const(2.0 / (dz.shape[-1] * dz.shape[-2]), dz)
    g = dz * c.unsqueeze(-1)
    return value, -g, g


def proportionality_grad(
    z0_j: Tensor,
    z1_j: Tensor,
    a_j: Tensor,
    z0_k: Tensor,
    z1_k: Tensor,
    a_k: Tensor,
    lam: float = 10.0,
    mask: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """(L_prop, dL/dz0_j, dL/dz1_j, dL/dz0_k, dL/dz1_k), d = m(dz_k) - m(dz_j):
    dL/d dz_k = w_b 2 d sim(a_k - a_j) 2 dz_k / D, dL/d dz_j = -(same) dz_j / dz_k."""
    dzj, dzk = z1_j - z0_j, z1_k - z0_k
    d = magnitude(dzk) - magnitude(dzj)
    sa = similarity(a_k - a_j, lam)
    per = d * d * sa
    c = (d * sa * _weights(per, mask, 4.0 / dzk.shape[-1])).unsqueeze(-1)
    gk, gj = dzk * c, dzj * c
    return _batch_mean(per, mask), gj, -gj, -gk, gk


def causality_grad(
    z_j: Tensor,
    a_j: Tensor,
    r_j: Tensor,
    z_k: Tensor,
    a_k: Tensor,
    r_k: Tensor,
    lam: float = 10.0,
    mask: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """(L_caus, dL/dz_j, dL/dz_k): dL/dz_k = -w_b lam sim(e) sim(a_k - a_j) (r_k - r_j)^2 2e / D,
    e = z_k - z_j, and dL/dz_j = -dL/dz_k."""
    dr = _flat_r(r_k, a_k) - _flat_r(r_j, a_j)
    e = z_k - z_j
    per = similarity(e, lam) * similarity(a_k - a_j, lam) * (dr * dr)
    g = e * (per * _weights(per, mask, -2.0 * lam / e.shape[-1])).unsqueeze(-1)
    return _batch_mean(per, mask), -g, g


def repeatability_grad(
    z0_j: Tensor,
    z1_j: Tensor,
    a_j: Tensor,
    z0_k: Tensor,
    z1_k: Tensor,
    a_k: Tensor,
    lam: float = 10.0,
    mask: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """(L_rep, dL/dz0_j, dL/dz1_j, dL/dz0_k, dL/dz1_k), dd = dz_k - dz_j, e = z0_k - z0_j:
    dL/d dd = w_b sim(e) sim(a) 2 dd / D and dL/de = -w_b lam m(dd) sim(e) sim(a) 2 e / D."""
    dd = (z1_k - z0_k) - (z1_j - z0_j)
    e = z0_k - z0_j
    dist = magnitude(dd)
    s = similarity(e, lam) * similarity(a_k - a_j, lam)
    per = dist * s
    ws = s * _weights(per, mask, 2.0 / dd.shape[-1])
    g_dd = dd * ws.unsqueeze(-1)
    g_e = e * (ws * dist * const(-lam, dd)).unsqueeze(-1)
    return _batch_mean(per, mask), g_dd - g_e, -g_dd, g_e - g_dd, g_dd


def prediction(pred: Tensor, target: Tensor) -> Tensor:
    """L_pred = 1/2 sum_{b,d} (s'_target - s'_pred)^2: tf.nn.l2_loss, a *sum*, not a mean.

    (The thesis says cross-entropy; the code took the squared error of the normalised, clipped
    next observation.) (..., B, D) -> (...).
    """
    e = target - pred
    return 0.5 * (e * e).sum((-2, -1))


def continuous_normalise(loss: Tensor, eps: float = 1e-5) -> Tensor:
    """L / (stop_gradient(|L|) + eps): value ~ +-1, gradient = grad(L) / (|L| + eps)."""
    return loss / (loss.detach().abs() + const(eps, loss))
