"""Initial-loss normalisation (branch ``init_norm``): L_k / (|L_k(0)| + 1e-12), eq. 13.

The constants are measured once, after the warm-up and before any training, on one batch of
``norm.init_samples`` transitions. The actor and critic losses are not normalised (the final
"noac" version). With ``legacy_initial_norm_shared`` (the fidelity switch, passed in) the critic
owner's constant divides both owners' terms, as coded.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

from torch import Tensor

from roboaux_lab.config import NormConfig
from roboaux_lab.losses.normalisers.base import NORMALISERS, Stateless


@NORMALISERS.register("initial")
class InitialNorm(Stateless):
    combine: ClassVar[Literal["ratio", "sum"]] = "sum"
    needs_calibration: ClassVar[bool] = True

    def __init__(self, norm: NormConfig, *, legacy_initial_norm_shared: bool = False) -> None:
        super().__init__(norm)
        self.shared = legacy_initial_norm_shared
        self.constants: dict[str, Tensor] = {}

    def _key(self, key: str) -> str:
        shared = "critic/" + key.split("/", 1)[1]
        if self.shared and shared in self.constants:
            return shared
        return key

    def calibrate(self, values: dict[str, Tensor]) -> None:
        self.constants = {k: v.detach().abs() + 1e-12 for k, v in values.items()}

    def aux(self, loss: Tensor, key: str) -> Tensor:
        if not self.constants:
            raise RuntimeError("initial normaliser used before calibrate()")
        return loss / self.constants[self._key(key)]

    def aux_slope(self, loss: Tensor, key: str) -> Tensor | float:
        """d/dL [L / c_k] = 1 / c_k."""
        if not self.constants:
            raise RuntimeError("initial normaliser used before calibrate()")
        return self.constants[self._key(key)].reciprocal()

    def state_dict(self) -> dict[str, Any]:
        return {"constants": dict(self.constants)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.constants = dict(state["constants"])
