"""No normalisation: raw losses, aux terms weighted and summed (branch ``nonorm``)."""

from __future__ import annotations

from typing import ClassVar, Literal

from roboaux_lab.losses.normalisers.base import NORMALISERS, Stateless


@NORMALISERS.register("none")
class NoNorm(Stateless):
    combine: ClassVar[Literal["ratio", "sum"]] = "sum"
