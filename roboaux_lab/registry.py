"""A tiny name -> object registry, so a new loss or normaliser is one registered file.

Names and aliases come from a :class:`~roboaux_lab.names.NameTable`: the registry holds only the
implementations, and refuses one whose name the table lacks, so config (which reads the table
without importing torch) and the registry cannot disagree.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Generic, TypeVar

from roboaux_lab.names import NameTable, UnknownNameError

T = TypeVar("T")

__all__ = ["Registry", "UnknownNameError"]


class Registry(Generic[T]):
    """Maps the canonical names of a name table (and their aliases) to registered objects."""

    def __init__(self, table: NameTable) -> None:
        self.table = table
        self.kind = table.kind
        self._items: dict[str, T] = {}

    def register(self, name: str) -> Callable[[T], T]:
        if name not in self.table.names:
            raise ValueError(
                f"{self.kind} {name!r} is not a canonical name in roboaux_lab.names; add it there"
            )

        def deco(obj: T) -> T:
            if name in self._items:
                raise ValueError(f"{self.kind} {name!r} registered twice")
            self._items[name] = obj
            return obj

        return deco

    def canonical(self, name: str) -> str:
        return self.table.canonical(name)

    def get(self, name: str) -> T:
        key = self.canonical(name)
        if key not in self._items:  # named in the table, its module never imported
            raise UnknownNameError(f"{self.kind} {key!r} has no registered implementation")
        return self._items[key]

    def names(self) -> list[str]:
        """Registered canonical names, in the table's order."""
        return [n for n in self.table.names if n in self._items]

    def choices(self) -> list[str]:
        """Canonical names and aliases, for error messages and --help."""
        return self.table.choices()

    def __contains__(self, name: object) -> bool:
        return name in self.table

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())
