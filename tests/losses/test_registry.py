"""Registry meta-tests: every registered loss has a golden case; names, aliases and errors.

Names and aliases live in one table, :mod:`roboaux_lab.names`; the registries hold implementations.
"""

from __future__ import annotations

import pytest
from test_aux_modules import GOLDEN

from roboaux_lab.losses import AUX_LOSSES, NORMALISERS
from roboaux_lab.names import AUX_LOSS_NAMES, NORMALISER_NAMES, NameTable
from roboaux_lab.registry import Registry, UnknownNameError

# Written out on purpose: study files use these (the released code's names), so they must keep
# resolving as they do today. A new alias needs no line here.
PUBLISHED_LOSS_ALIASES = {
    "temporal_coherence": "tc",
    "proportionality": "prop",
    "causality": "caus",
    "repeatability": "repeat",
    "prediction": "predict",
}
PUBLISHED_NORM_ALIASES = {
    "no_norm": "none",
    "clip_norm": "clip",
    "init_norm": "initial",
    "cont_norm": "continuous",
}


def test_every_registered_loss_has_a_golden_case() -> None:
    # a new loss cannot land without its hand-computed case in test_aux_modules.GOLDEN
    assert set(AUX_LOSSES.names()) == set(GOLDEN)


@pytest.mark.parametrize(
    ("registry", "table"), [(AUX_LOSSES, AUX_LOSS_NAMES), (NORMALISERS, NORMALISER_NAMES)]
)
def test_every_name_in_the_table_is_registered_and_nothing_else(
    registry: Registry[object], table: NameTable
) -> None:
    assert registry.table is table
    assert registry.names() == list(table.names)


def test_a_name_the_table_lacks_cannot_be_registered() -> None:
    reg: Registry[int] = Registry(NameTable("thing", {"a": ("alpha",)}))
    with pytest.raises(ValueError, match=r"'b' is not a canonical name in roboaux_lab\.names"):
        reg.register("b")
    with pytest.raises(ValueError, match="not a canonical name"):
        reg.register("alpha")  # an alias is not a name to register under
    with pytest.raises(ValueError, match="not a canonical name"):
        AUX_LOSSES.register("my_new_loss")
    assert "b" not in reg and reg.names() == []


def test_a_table_name_without_implementation_is_a_clear_error() -> None:
    reg: Registry[int] = Registry(NameTable("thing", {"a": ("alpha",), "b": ()}))
    reg.register("a")(1)
    assert reg.get("alpha") == 1
    with pytest.raises(UnknownNameError, match="thing 'b' has no registered implementation"):
        reg.get("b")
    assert reg.names() == ["a"]


def test_normalisers_are_exactly_the_four_variants() -> None:
    assert set(NORMALISERS.names()) == {"none", "clip", "initial", "continuous"}
    assert len(NORMALISERS.names()) == 4


@pytest.mark.parametrize(
    ("registry", "aliases"), [(AUX_LOSSES, PUBLISHED_LOSS_ALIASES), (NORMALISERS, PUBLISHED_NORM_ALIASES)]
)
def test_aliases_resolve(registry: Registry[object], aliases: dict[str, str]) -> None:
    for alias, name in aliases.items():
        assert registry.canonical(alias) == name
        assert registry.get(alias) is registry.get(name)
        assert alias in registry
    # every alias the registry knows resolves to a registered canonical name
    for alias in set(registry.choices()) - set(registry.names()):
        assert registry.canonical(alias) in registry.names()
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
    reg: Registry[int] = Registry(NameTable("thing", {"a": ("alpha",), "b": ()}))
    reg.register("a")(1)
    with pytest.raises(ValueError, match="registered twice"):
        reg.register("a")(2)
    reg.register("b")(3)
    assert reg.get("a") == 1 and reg.get("alpha") == 1 and reg.get("b") == 3
    assert reg.names() == ["a", "b"]


def test_a_table_refuses_a_name_twice() -> None:
    with pytest.raises(ValueError, match="unique"):
        NameTable("thing", {"a": ("alpha",), "b": ("alpha",)})
    with pytest.raises(ValueError, match="unique"):
        NameTable("thing", {"a": ("b",), "b": ()})
