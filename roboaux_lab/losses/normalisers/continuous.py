"""Continuous normalisation (thesis 6.3): L / (stop_gradient(|L|) + eps), eq. 14.

Every aux term is ~1 in value at every step, so none fades as it is optimised; with
``norm.main_losses`` the actor and critic losses are normalised too (as in the text and the
code), and eq. 15 weighs the aux sum at ``norm.aux_ratio`` of them.
"""

from __future__ import annotations

from typing import ClassVar, Literal

from torch import Tensor

from roboaux_lab.losses.functional import continuous_normalise
from roboaux_lab.losses.normalisers.base import NORMALISERS, Stateless
from roboaux_lab.stacked import const


@NORMALISERS.register("continuous")
class ContinuousNorm(Stateless):
    combine: ClassVar[Literal["ratio", "sum"]] = "ratio"
    slope_ignores_key: ClassVar[bool] = True

    def main(self, loss: Tensor) -> Tensor:
        return continuous_normalise(loss, self.norm.eps) if self.norm.main_losses else loss

    def aux(self, loss: Tensor, key: str) -> Tensor:
        return continuous_normalise(loss, self.norm.eps)

    def main_slope(self, loss: Tensor) -> Tensor | float:
        return self.aux_slope(loss, "") if self.norm.main_losses else 1.0

    def aux_slope(self, loss: Tensor, key: str) -> Tensor | float:
        """d/dL [L / (sg(|L|) + eps)] = 1 / (|L| + eps)."""
        return (loss.detach().abs() + const(self.norm.eps, loss)).reciprocal()
