"""The one table of names: aux losses, normalisers, their aliases, and the groups reports draw.

Config canonicalises with it, the loss and normaliser registries refuse a name it lacks, and
reports label arms with it, all without importing torch (this module is stdlib-only). A new
loss is one line here, one registered file in ``roboaux_lab/losses/`` and its test.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping


class UnknownNameError(KeyError):
    """An unknown loss or normaliser name; the message lists the valid choices."""

    def __str__(self) -> str:  # KeyError quotes its argument; we want a readable line
        return str(self.args[0])


class NameTable:
    """Canonical names (in this order) and the aliases that resolve to them."""

    def __init__(self, kind: str, table: Mapping[str, tuple[str, ...]]) -> None:
        self.kind = kind
        self._names = tuple(table)
        self._aliases = {alias: name for name, aliases in table.items() for alias in aliases}
        clash = set(self._names) & set(self._aliases)
        if clash or len(self._aliases) != sum(len(a) for a in table.values()):
            raise ValueError(f"{kind} names and aliases must be unique: {sorted(clash)}")

    @property
    def names(self) -> tuple[str, ...]:
        return self._names

    @property
    def aliases(self) -> dict[str, str]:
        """alias -> canonical name."""
        return dict(self._aliases)

    def canonical(self, name: str) -> str:
        if name in self._names:
            return name
        if name in self._aliases:
            return self._aliases[name]
        raise UnknownNameError(f"unknown {self.kind} {name!r}; valid: {', '.join(self.choices())}")

    def resolve(self, name: str) -> str:
        """The canonical name of ``name``, or ``name`` itself when the table does not know it."""
        return self._aliases.get(name, name)

    def choices(self) -> list[str]:
        """Canonical names, then aliases: for error messages and --help."""
        return [*self._names, *self._aliases]

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and (name in self._names or name in self._aliases)

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)


AUX_LOSS_NAMES = NameTable(
    "aux loss",
    {
        "caus": ("causality",),
        "predict": ("prediction",),
        "prop": ("proportionality",),
        "repeat": ("repeatability",),
        "tc": ("temporal_coherence",),
    },
)
"""The short names are canonical (they are what configs store and hashes cover)."""

NORMALISER_NAMES = NameTable(
    "normaliser",
    {
        "clip": ("clip_norm",),
        "continuous": ("cont_norm",),
        "initial": ("init_norm",),
        "none": ("no_norm",),
    },
)
"""The aliases are the released code's branch names."""

PRIORS = ("caus", "prop", "repeat", "tc")
"""The four robotic priors: the thesis' "all" arm (predict is not one of them)."""
NORM_ORDER = ("none", "clip", "initial", "continuous")
"""The normalisers in the thesis' order (section 6, figure 8)."""
