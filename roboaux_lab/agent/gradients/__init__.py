"""How an update's gradients are computed (``ddpg.backprop``): one interface, two paths.

* :class:`~roboaux_lab.agent.gradients.autograd.AutogradPath`: PyTorch autograd, with the
  blocks' LayerNorm + ReLU as the fused C op where the kernels load. Computes everything.
* :class:`~roboaux_lab.agent.gradients.manual.ManualPath`: hand-written backward passes and the
  losses' closed-form gradients, for the networks of :mod:`roboaux_lab.agent.networks` only. It
  leaves to autograd the steps it has no closed form for (:meth:`GradientPath.autograd_steps`)
  and refuses, at agent construction, anything else it does not implement (:meth:`supports`).

A path is built from the agent's public parts (:mod:`roboaux_lab.agent.parts`) and reads
nothing else. Both give the same gradients to float rounding (tests/agent/gradients/test_paths.py);
what the manual one buys is measured by bench/throughput.py (docs/fidelity.md).
"""

from __future__ import annotations

from typing import ClassVar, Literal, NamedTuple, Protocol

from torch import Tensor

from roboaux_lab.agent.parts import TrainBatch
from roboaux_lab.config import ConfigError, RunConfig

Step = Literal["main", "aux"]
"""main: the actor and critic step (one Adam); aux: the separate aux step (its own Adam)."""


class GradientPathError(ConfigError):
    """``ddpg.backprop`` names a path that cannot compute this config (one line, at construction)."""


class MainResult(NamedTuple):
    stats: dict[str, Tensor]
    """(S,) statistics: health always, train/* and aux/* (joint) when recording."""
    flat_actor: list[Tensor]
    """The applied gradients (after the normaliser), laid out as the optimiser's actor sets."""
    flat_critic: list[Tensor]


class GradientPath(Protocol):
    name: ClassVar[str]

    @classmethod
    def supports(cls, cfg: RunConfig) -> str | None:
        """None if this path can train ``cfg`` (some steps perhaps on autograd); else why not."""
        ...

    def autograd_steps(self) -> dict[Step, str]:
        """The steps this path leaves to autograd for its config, each with the reason."""
        ...

    @property
    def ops(self) -> str:
        """How its LayerNorm blocks run: "fused C kernels" or "torch ops"."""
        ...

    def main(self, b: TrainBatch, record: bool) -> MainResult:
        """Computes the actor's and critic's gradients and steps their Adam."""
        ...

    def aux(self, b: TrainBatch, record: bool) -> dict[str, Tensor]:
        """Computes the separate aux step's gradients and steps its Adam; returns aux/* and
        grads/aux statistics when recording."""
        ...


def describe(
    main: GradientPath,
    aux: GradientPath | None,
    reasons: dict[Step, str],
    diagnostics: GradientPath | None,
) -> str:
    """The job log's account of which path computes each step, e.g. "main step: manual (fused C
    kernels); aux step: autograd (torch ops; predict has no closed form)". ``reasons``: why a
    step is not on the configured path; ``diagnostics``: the path of the per-epoch diagnostics
    step's aux part where it is not the aux step's."""

    def how(step: Step, path: GradientPath) -> str:
        why = f"; {reasons[step]}" if step in reasons else ""
        return f"{path.name} ({path.ops}{why})"

    if aux is None:
        return f"main step: {how('main', main)}; no separate aux step"
    diag = ""
    if diagnostics is not None:
        diag = f", {diagnostics.name} ({diagnostics.ops}) on the one diagnostics step per epoch"
    if (main.name, main.ops) == (aux.name, aux.ops):  # one path (or an aux group's own copy of it)
        return f"main and aux steps: {how('main', main)}{diag}"
    return f"main step: {how('main', main)}; aux step: {how('aux', aux)}{diag}"
