"""One typed configuration tree for a training run, its profiles and budgets (stdlib only).

- :mod:`~roboaux_lab.config.schema`: the frozen dataclasses, canonical JSON and the job hash;
- :mod:`~roboaux_lab.config.overrides`: dotted-key overrides, ``config_keys``, ``from_dict``;
- :mod:`~roboaux_lab.config.checks`: canonical names (from :mod:`roboaux_lab.names`), range checks;
- :mod:`~roboaux_lab.config.profiles`: profiles, budgets and :func:`make_config`;
- :mod:`~roboaux_lab.config.packing`: which jobs may share a pack (:func:`pack_key`).
"""

from __future__ import annotations

from roboaux_lab.config.checks import canonical_names, check_values
from roboaux_lab.config.overrides import apply_overrides, apply_overrides_section, config_keys, from_dict
from roboaux_lab.config.packing import main_norm, pack_config, pack_key
from roboaux_lab.config.profiles import BUDGETS, PROFILES, make_config
from roboaux_lab.config.schema import (
    SCHEMA_VERSION,
    ApplyTo,
    AuxConfig,
    ConfigError,
    DDPGConfig,
    EnvConfig,
    FidelityConfig,
    LoopConfig,
    NetConfig,
    NormConfig,
    Owner,
    RunConfig,
)

__all__ = [
    "BUDGETS",
    "PROFILES",
    "SCHEMA_VERSION",
    "ApplyTo",
    "AuxConfig",
    "ConfigError",
    "DDPGConfig",
    "EnvConfig",
    "FidelityConfig",
    "LoopConfig",
    "NetConfig",
    "NormConfig",
    "Owner",
    "RunConfig",
    "apply_overrides",
    "apply_overrides_section",
    "canonical_names",
    "check_values",
    "config_keys",
    "from_dict",
    "main_norm",
    "make_config",
    "pack_config",
    "pack_key",
]
