"""Which jobs may train together in one pack: everything but the fields only the aux step reads.

A pack shares one stacked main step (actor and critic), one env loop, one replay layout and one
sampling schedule; each *arm* of it (members whose configs differ only in seed) runs its own aux
step on its rows of the stacked weights. So members may differ in

* the seed;
* what the separate aux step alone reads: ``aux.losses``, ``aux.apply_to``, ``aux.lam``,
  ``aux.weights`` and the aux-side fidelity switches (:data:`AUX_SIDE_SWITCHES`);
* the normaliser, as far as it leaves the actor's and critic's losses and gradients alone:
  ``none`` and ``initial`` always do, ``continuous`` with ``norm.main_losses = false`` does.
  A normaliser that acts on the main step (``clip`` on every gradient, ``continuous`` on the
  main losses) keeps its name and the fields that act there in the key; its aux-only fields
  (``aux_ratio``, ``init_samples``) are free.

With ``aux.update = joint`` the aux terms are part of the main step, so such a pack is seeds only.
Everything here is stdlib: the store computes the key without torch.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace

from roboaux_lab.config.schema import SCHEMA_VERSION, AuxConfig, FidelityConfig, NormConfig, RunConfig

AUX_SIDE_SWITCHES = (
    "legacy_actor_aux_bug",
    "legacy_ignore_apply_to",
    "legacy_predict_head_only",
    "legacy_aux_lr_actor",
    "legacy_initial_norm_shared",
)
"""Fidelity switches that change only which representation the aux step trains, how, or with
which learning rate and constants (docs/fidelity.md)."""

MAIN_NORM_FIELDS: dict[str, tuple[str, ...]] = {"clip": ("clip_value", "clip_mode"), "continuous": ("eps",)}
"""The normaliser fields the main step reads, for the normalisers that act on it."""


def main_norm(norm: NormConfig) -> NormConfig:
    """What of ``norm`` the actor's and critic's step sees: ``none`` where it leaves them alone."""
    acts_on_main = norm.name == "clip" or (norm.name == "continuous" and norm.main_losses)
    if not acts_on_main:
        return NormConfig(name="none")
    base = NormConfig(name=norm.name)
    return replace(base, **{f: getattr(norm, f) for f in MAIN_NORM_FIELDS[norm.name]})


def pack_config(cfg: RunConfig) -> RunConfig:
    """``cfg`` with every field a pack's members may differ in set to its default (seed 0)."""
    if cfg.aux.update == "joint":
        return cfg.without_seed()
    aux = replace(AuxConfig(), update=cfg.aux.update, pair_min=cfg.aux.pair_min, pair_max=cfg.aux.pair_max)
    defaults = FidelityConfig()
    fidelity = replace(cfg.fidelity, **{k: getattr(defaults, k) for k in AUX_SIDE_SWITCHES})
    return replace(cfg, seed=0, aux=aux, norm=main_norm(cfg.norm), fidelity=fidelity)


def pack_key(cfg: RunConfig) -> str:
    """Equal for jobs that may share a pack (:func:`pack_config`); a 64-hex SHA-256."""
    payload = {"pack_key": SCHEMA_VERSION, "config": json.loads(pack_config(cfg).canonical_json())}
    return hashlib.sha256(json.dumps(payload, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def arm_config(cfg: RunConfig) -> RunConfig:
    """The config an arm of a pack shares: equal for members that differ only in seed."""
    return cfg.without_seed()
