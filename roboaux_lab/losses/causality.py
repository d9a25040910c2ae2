"""Causality: L_caus = mean_b[ sim(z_k - z_j) sim(a_k - a_j) (r_k - r_j)^2 ] (thesis eq. 9)."""

from __future__ import annotations

from typing import ClassVar

from torch import Tensor

from roboaux_lab.losses.base import AUX_LOSSES, AuxBatch, NoHead
from roboaux_lab.losses.functional import Coefs, PairTerms, causality, causality_coefs


@AUX_LOSSES.register("caus")
class Causality(NoHead):
    needs: ClassVar[frozenset[str]] = frozenset({"zk"})

    def __call__(self, x: AuxBatch, lam: float) -> Tensor:
        assert x.zk is not None
        return causality(x.z0, x.a, x.r, x.zk, x.ak, x.rk, lam, x.mask)

    def grad(self, t: PairTerms) -> tuple[Tensor, Coefs]:
        """The loss and its gradient as coefficients on the batch's shared differences."""
        return causality_coefs(t)
