"""The one place where aux terms are weighted, normalised and added up."""

from __future__ import annotations

from collections.abc import Mapping

import torch
from torch import Tensor

from roboaux_lab.losses.normalisers.base import Normaliser


def combine_aux(
    raw: dict[str, Tensor], norm: Normaliser, *, weights: Mapping[str, float], aux_ratio: float
) -> Tensor:
    """One owner's aux loss from its raw terms {"<owner>/<loss>": (S,)}.

    ratio: aux_ratio * sum_k w_k N(L_k) / n (eq. 15; the code's Σ/(2 n) over two owners);
    sum:   sum_k w_k N(L_k). ``weights`` is ``aux.weights`` (default 1), ``aux_ratio`` ``norm.aux_ratio``.
    """
    terms = []
    for key, v in raw.items():
        w = weights.get(key.split("/", 1)[1], 1.0)
        terms.append(norm.aux(v, key) if w == 1.0 else w * norm.aux(v, key))
    total = terms[0]
    for t in terms[1:]:
        total = total + t
    if norm.combine == "ratio":
        total = total * (aux_ratio / len(terms))
    return total


def term_weights(
    names: list[str], norm: Normaliser, *, weights: Mapping[str, float], aux_ratio: float
) -> Tensor:
    """d combine_aux / d N(L_k) per loss, shaped (loss, 1, 1): w_k, times aux_ratio / n for ratio."""
    scale = aux_ratio / len(names) if norm.combine == "ratio" else 1.0
    return torch.tensor([weights.get(n, 1.0) * scale for n in names]).view(-1, 1, 1)


def stacked_slopes(
    values: Tensor, names: list[str], owners: list[str], norm: Normaliser, weights: Tensor
) -> Tensor:
    """d combine_aux / d raw term for every term, stacked (loss, owner, member) like ``values``
    (values[l, i] is loss names[l] of owner owners[i]); ``weights`` from :func:`term_weights`.
    One normaliser call when its slope ignores the key."""
    if norm.slope_ignores_key:
        d = torch.as_tensor(norm.aux_slope(values, ""), dtype=values.dtype)
    else:
        d = torch.stack(
            [
                torch.stack(
                    [
                        torch.as_tensor(norm.aux_slope(values[i, j], f"{o}/{n}"), dtype=values.dtype).expand(
                            values.shape[-1]
                        )
                        for j, o in enumerate(owners)
                    ]
                )
                for i, n in enumerate(names)
            ]
        )
    return d * weights
