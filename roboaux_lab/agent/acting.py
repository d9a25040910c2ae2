"""The acting policy in numpy.

Acting runs the perturbed actor on one observation per member at every env step. At that size
torch's per-operation overhead is nearly all of the cost; numpy's is a fraction of it. Products
are per member and reductions per row, so a member's actions do not depend on its pack. The
arrays are views of the perturbed parameters (torch tensors updated in place at every episode
start), so they never go stale.
"""

from __future__ import annotations

import numpy as np

from roboaux_lab.stacked import LN_EPS, Params


class NumpyActor:
    """mu(x) = tanh(Dense(g(x))), g = (Dense -> LayerNorm -> ReLU) x depth, as in networks.actor."""

    def __init__(self, p: Params) -> None:
        arr = {k: v.detach().numpy() for k, v in p.items()}
        self.layers: list[tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]] = []
        i = 0
        while f"repr.{i}.w" in arr:
            self.layers.append(
                (arr[f"repr.{i}.w"], arr[f"repr.{i}.b"], arr.get(f"repr.{i}.ln_g"), arr.get(f"repr.{i}.ln_b"))
            )
            i += 1
        self.head = (arr["pi.w"], arr["pi.b"])

    def act(self, x: np.ndarray) -> np.ndarray:
        """Actions (S, A) in [-1, 1] for one normalised float32 observation per member (S, D)."""
        h = x[:, None, :]
        for w, b, g, beta in self.layers:
            h = np.matmul(h, w)  # one small product per member: a member's bits ignore the pack
            h += b
            if g is not None:
                inv = np.float32(1.0 / h.shape[-1])
                h -= h.sum(-1, keepdims=True) * inv
                var = np.einsum("sij,sij->si", h, h)[..., None] * inv  # per-row dot products
                h *= 1.0 / np.sqrt(var + np.float32(LN_EPS))
                h *= g
                h += beta
            np.maximum(h, 0.0, out=h)
        w, b = self.head
        return np.tanh(np.matmul(h, w) + b)[:, 0]
