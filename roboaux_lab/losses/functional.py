"""The robotic auxiliary losses as pure functions (Chericì 2018, thesis section 4.1; docs/fidelity.md).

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

import functools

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
# The losses read z only through three differences of one batch, dz_j = z1_j - z0_j,
# dz_k = z1_k - z0_k and e = z0_k - z0_j, so each loss gives its gradient as per-sample
# coefficients on them: dL/d t = sum_u u * C[(t, u)][..., None] for t, u in {dz_j, dz_k, e}.
# The differences, their magnitudes and sim(a_k - a_j) are computed once for all losses
# (PairTerms), and the full-size work is a handful of multiply-adds (z_grads). With
# m'(x) = 2x / D and sim'(x) = -lam sim(x) 2x / D; w_b = 1/B, or mask_b / max(sum_b mask_b, 1).

Coefs = dict[tuple[str, str], Tensor]


class PairTerms:
    """What the losses share on one batch; z (..., B, D) as in AuxBatch, computed on first use."""

    def __init__(
        self,
        z0: Tensor,
        z1: Tensor | None,
        zk: Tensor | None,
        zk1: Tensor | None,
        a: Tensor,
        ak: Tensor,
        r: Tensor,
        rk: Tensor,
        lam: float,
        mask: Tensor | None,
    ) -> None:
        self.z0, self.z1, self.zk, self.zk1 = z0, z1, zk, zk1
        self.a, self.ak, self.r, self.rk, self.lam, self.mask = a, ak, r, rk, lam, mask
        self.dim, self.batch = z0.shape[-1], z0.shape[-2]

    @functools.cached_property
    def dz_j(self) -> Tensor:
        assert self.z1 is not None
        return self.z1 - self.z0

    @functools.cached_property
    def dz_k(self) -> Tensor:
        assert self.zk is not None and self.zk1 is not None
        return self.zk1 - self.zk

    @functools.cached_property
    def e(self) -> Tensor:
        assert self.zk is not None
        return self.zk - self.z0

    @functools.cached_property
    def m_dz_j(self) -> Tensor:
        return magnitude(self.dz_j)

    @functools.cached_property
    def m_dz_k(self) -> Tensor:
        return magnitude(self.dz_k)

    @functools.cached_property
    def sim_e(self) -> Tensor:
        return similarity(self.e, self.lam)

    @functools.cached_property
    def sim_a(self) -> Tensor:
        """sim(a_k - a_j)."""
        return similarity(self.ak - self.a, self.lam)

    @functools.cached_property
    def _w(self) -> Tensor | None:
        if self.mask is None:
            return None
        m = self.mask.to(self.z0.dtype)
        return m / m.sum(-1, keepdim=True).clamp(min=1.0)

    def weights(self, like: Tensor, scale: float) -> Tensor:
        """scale * w_b."""
        w = self._w
        return const(scale / self.batch, like) if w is None else w * const(scale, like)

    def mean(self, per_sample: Tensor) -> Tensor:
        """mean_b with the pair mask: sum_b w_b per_sample_b."""
        w = self._w
        return _batch_mean(per_sample, None) if w is None else (per_sample * w).sum(-1)


def temporal_coherence_coefs(t: PairTerms) -> tuple[Tensor, Coefs]:
    """L_tc and C[(dz_j, dz_j)] = (exp(-lam m(a)) - lam sim(dz) m(a)) 2 / (D B) (no mask)."""
    ma = magnitude(t.a)
    nl = const(-t.lam, ma)
    e_dz, e_a = torch.exp(t.m_dz_j * nl), torch.exp(ma * nl)
    value = _batch_mean(e_dz * ma + e_a * t.m_dz_j, None)
    c = torch.addcmul(e_a, e_dz, ma, value=-t.lam) * const(2.0 / (t.dim * t.batch), ma)
    return value, {("dz_j", "dz_j"): c}


def proportionality_coefs(t: PairTerms) -> tuple[Tensor, Coefs]:
    """L_prop and, with d = m(dz_k) - m(dz_j), C[(dz_k, dz_k)] = -C[(dz_j, dz_j)] = 4 w d sim(a) / D."""
    d = t.m_dz_k - t.m_dz_j
    ds = d * t.sim_a
    c = ds * t.weights(d, 4.0 / t.dim)
    return t.mean(ds * d), {("dz_k", "dz_k"): c, ("dz_j", "dz_j"): -c}


def causality_coefs(t: PairTerms) -> tuple[Tensor, Coefs]:
    """L_caus and C[(e, e)] = -2 lam w sim(e) sim(a) (r_k - r_j)^2 / D."""
    dr = _flat_r(t.rk, t.ak) - _flat_r(t.r, t.a)
    per = t.sim_e * t.sim_a * (dr * dr)
    return t.mean(per), {("e", "e"): per * t.weights(per, -2.0 * t.lam / t.dim)}


def repeatability_coefs(t: PairTerms) -> tuple[Tensor, Coefs]:
    """L_rep and, with dd = dz_k - dz_j, s = sim(e) sim(a), c = 2 w s / D: dL/d dd = c dd
    (so C[(dz_k, dz_k)] = C[(dz_j, dz_j)] = c, C[(dz_k, dz_j)] = C[(dz_j, dz_k)] = -c) and
    C[(e, e)] = -lam m(dd) c."""
    dist = magnitude(t.dz_k - t.dz_j)
    s = t.sim_e * t.sim_a
    c = s * t.weights(s, 2.0 / t.dim)
    nc = -c
    coefs = {("dz_k", "dz_k"): c, ("dz_j", "dz_j"): c, ("dz_k", "dz_j"): nc, ("dz_j", "dz_k"): nc}
    coefs[("e", "e")] = c * dist * const(-t.lam, c)
    return t.mean(dist * s), coefs


def add_coefs(total: Coefs, coefs: Coefs, scale: Tensor | None = None) -> None:
    """total += scale * coefs, per key (scale (..., 1) broadcasts over the batch)."""
    for key, c in coefs.items():
        if scale is not None:
            total[key] = c * scale if key not in total else torch.addcmul(total[key], c, scale)
        else:
            total[key] = c if key not in total else total[key] + c


def z_grads(t: PairTerms, coefs: Coefs, out: dict[str, Tensor] | None = None) -> dict[str, Tensor]:
    """dL/dz for z0, z1, zk, zk1 (those the coefficients reach) from summed coefficients.

    ``out``: where to write each z's gradient (views of one buffer, so no concatenation follows);
    a z in ``out`` that no coefficient reaches gets zeros.
    """
    o = out or {}
    basis = {"dz_j": lambda: t.dz_j, "dz_k": lambda: t.dz_k, "e": lambda: t.e}
    dest = {"dz_j": o.get("z1"), "dz_k": o.get("zk1")}  # dz_j's gradient is z1's, dz_k's zk1's
    g: dict[str, Tensor] = {}
    for (target, u), c in coefs.items():
        term_u, col = basis[u](), c.unsqueeze(-1)
        if target in g:
            g[target].addcmul_(term_u, col)  # a tensor of ours: fresh, or its destination
        else:
            g[target] = torch.mul(term_u, col, out=dest.get(target))
    gj, gk, ge = g.get("dz_j"), g.get("dz_k"), g.get("e")
    res: dict[str, Tensor] = {}
    if gj is not None:
        res["z1"] = gj
    if gk is not None:
        res["zk1"] = gk
    if ge is not None:  # zk = z0_k enters e and dz_k; z0 = z0_j enters dz_j and e
        res["zk"] = torch.sub(ge, gk, out=o.get("zk")) if gk is not None else _put(ge, o.get("zk"))
        res["z0"] = (
            torch.add(gj, ge, out=o.get("z0")).neg_() if gj is not None else torch.neg(ge, out=o.get("z0"))
        )
    else:
        if gk is not None:
            res["zk"] = torch.neg(gk, out=o.get("zk"))
        if gj is not None:
            res["z0"] = torch.neg(gj, out=o.get("z0"))
    for z, d in o.items():
        if z not in res:
            res[z] = d.zero_()
    return res


def _put(x: Tensor, dest: Tensor | None) -> Tensor:
    return x if dest is None else dest.copy_(x)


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
