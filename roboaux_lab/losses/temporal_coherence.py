"""Temporal coherence: L_tc = mean_b[ sim(dz) m(a) + exp(-lam m(a)) m(dz) ] (thesis eq. 7)."""

from __future__ import annotations

from typing import ClassVar

from torch import Tensor

from roboaux_lab.losses.base import AUX_LOSSES, AuxBatch, NoHead
from roboaux_lab.losses.functional import Coefs, PairTerms, temporal_coherence, temporal_coherence_coefs


@AUX_LOSSES.register("tc")
class TemporalCoherence(NoHead):
    needs: ClassVar[frozenset[str]] = frozenset({"z1"})

    def __call__(self, x: AuxBatch, lam: float) -> Tensor:
        assert x.z1 is not None
        return temporal_coherence(x.z0, x.z1, x.a, lam)

    def grad(self, t: PairTerms) -> tuple[Tensor, Coefs]:
        """The loss and its gradient as coefficients on the batch's shared differences."""
        return temporal_coherence_coefs(t)
