"""Registry meta-tests: every registered loss has a golden case; names, aliases and errors."""

from __future__ import annotations

import pytest
from test_aux_modules import GOLDEN

from roboaux_lab.losses import AUX_LOSSES, NORMALISERS
from roboaux_lab.registry import Registry, UnknownNameError

LOSS_ALIASES = {
    "temporal_coherence": "tc",
    "proportionality": "prop",
    "causality": "caus",
    "repeatability": "repeat",
    "prediction": "predict",
}
NORM_ALIASES = {"no_norm": "none", "clip_norm": "clip", "init_norm": "initial", "cont_norm": "continuous"}


def test_every_registered_loss_has_a_golden_case() -> None:
    # a new loss cannot land without its hand-computed case in test_aux_modules.GOLDEN
    assert set(AUX_LOSSES.names()) == set(GOLDEN)


def test_normalisers_are_exactly_the_four_variants() -> None:
    assert set(NORMALISERS.names()) == {"none", "clip", "initial", "continuous"}
    assert len(NORMALISERS.names()) == 4


@pytest.mark.parametrize(("registry", "aliases"), [(AUX_LOSSES, LOSS_ALIASES), (NORMALISERS, NORM_ALIASES)])
def test_aliases_resolve(registry: Registry[object], aliases: dict[str, str]) -> None:
    for alias, name in aliases.items():
        assert registry.canonical(alias) == name
        assert registry.get(alias) is registry.get(name)
        assert alias in registry
    # every alias the registry knows is one listed here (and resolves to a canonical name)
    assert set(registry.choices()) - set(registry.names()) == set(aliases)
    for name in registry.names():
        assert registry.canonical(name) == name
        assert name in registry
    assert list(registry) == registry.names()


@pytest.mark.parametrize("registry", [AUX_LOSSES, NORMALISERS])
def test_unknown_name_lists_valid_choices(registry: Registry[object]) -> None:
    with pytest.raises(UnknownNameError) as info:
        registry.get("no_such_thing")
    msg = str(info.value)
    assert "'no_such_thing'" in msg
    assert registry.kind in msg
    for choice in registry.choices():
        assert choice in msg
    assert isinstance(info.value, KeyError)
    assert "no_such_thing" not in registry
    assert 3 not in registry


def test_unknown_name_message_is_not_keyerror_quoted() -> None:
    with pytest.raises(UnknownNameError) as info:
        AUX_LOSSES.canonical("bogus")
    assert str(info.value).startswith("unknown aux loss 'bogus'; valid: ")


def test_duplicate_registration_is_refused() -> None:
    reg: Registry[int] = Registry("thing")
    reg.register("a", aliases=("alpha",))(1)
    with pytest.raises(ValueError, match="registered twice"):
        reg.register("a")(2)
    with pytest.raises(ValueError, match="registered twice"):
        reg.register("b", aliases=("alpha",))(3)
    with pytest.raises(ValueError, match="registered twice"):
        reg.register("alpha")(4)
    assert reg.get("a") == 1 and reg.get("alpha") == 1
    assert reg.names() == ["a"]


def test_the_reports_alias_tables_match_the_registries() -> None:
    # reports never import torch, so they keep their own copy of the aliases: it must not drift
    from roboaux_lab.reports import roles

    assert roles.LOSS_ALIASES == LOSS_ALIASES
    assert roles.NORM_ALIASES == NORM_ALIASES
    assert set(roles.PRIORS) == set(AUX_LOSSES.names()) - {"predict"}
    assert set(roles.NORM_ORDER) == set(NORMALISERS.names())
