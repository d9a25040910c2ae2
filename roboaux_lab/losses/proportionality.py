"""Proportionality: L_prop = mean_b[ (m(dz_k) - m(dz_j))^2 sim(a_k - a_j) ] (thesis eq. 8)."""

from __future__ import annotations

from typing import ClassVar

from torch import Tensor

from roboaux_lab.losses.base import AUX_LOSSES, AuxBatch, NoHead
from roboaux_lab.losses.functional import Coefs, PairTerms, proportionality, proportionality_coefs


@AUX_LOSSES.register("prop")
class Proportionality(NoHead):
    needs: ClassVar[frozenset[str]] = frozenset({"z1", "zk", "zk1"})

    def __call__(self, x: AuxBatch, lam: float) -> Tensor:
        assert x.z1 is not None and x.zk is not None and x.zk1 is not None
        return proportionality(x.z0, x.z1, x.a, x.zk, x.zk1, x.ak, lam, x.mask)

    def grad(self, t: PairTerms) -> tuple[Tensor, Coefs]:
        """The loss and its gradient as coefficients on the batch's shared differences."""
        return proportionality_coefs(t)
