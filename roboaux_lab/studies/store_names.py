"""A study's name in the run store: ``NAME``, ``NAME@BUDGET``, ``NAME+PROFILE``, ``NAME[k=v,...]``.

A run with the study file's own budget, profile and base is stored under the file's name; every
change on the command line adds its part, in this order, so that runs of different configs never
share a study (and a report never averages them together)::

    individual-losses                       the file as written
    individual-losses@smoke                 --budget smoke
    individual-losses@smoke+code            --budget smoke --profile code
    individual-losses+code[ddpg.tau=0.005]  --profile code --set ddpg.tau=0.005

:func:`run_flags` turns a store name back into the ``study run`` flags that produce it.
"""

from __future__ import annotations

import json
import re
import shlex
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

MAX_LENGTH = 200
"""The store's column width for study names."""
_PARTS = re.compile(
    r"^(?P<study>[^@+\[]*)(?:@(?P<budget>[^+\[]*))?(?:\+(?P<profile>[^\[]*))?(?:\[(?P<sets>.*)\])?$"
)
_SET_SPLIT = re.compile(r",(?=[A-Za-z_][A-Za-z0-9_.]*=)")  # a comma that starts the next key=


@dataclass(frozen=True, slots=True)
class StoreName:
    study: str
    budget: str | None = None
    """None: the study file's own budget."""
    profile: str | None = None
    """None: the study file's own profile."""
    sets: tuple[str, ...] = ()
    """``key=value`` base overrides from ``--set``, sorted by key."""

    def __str__(self) -> str:
        text = self.study
        text += f"@{self.budget}" if self.budget else ""
        text += f"+{self.profile}" if self.profile else ""
        text += f"[{','.join(self.sets)}]" if self.sets else ""
        return text


def set_text(sets: Mapping[str, Any]) -> tuple[str, ...]:
    """``--set`` overrides as sorted ``key=value`` items; values as ``--set`` reads them back."""
    return tuple(f"{k}={_value(v)}" for k, v in sorted(sets.items()))


def _value(v: Any, *, inner: bool = False) -> str:
    """A TOML value as ``--set`` parses it (a bare word stands for itself outside arrays)."""
    if isinstance(v, str):
        return v if not inner and _reads_as_word(v) else json.dumps(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list | tuple):
        return "[" + ",".join(_value(x, inner=True) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ",".join(f"{json.dumps(str(k))}={_value(x, inner=True)}" for k, x in v.items()) + "}"
    return json.dumps(v)  # 0.01, 1e-09, 64


def _reads_as_word(v: str) -> bool:
    try:
        tomllib.loads(f"v = {v}")
    except tomllib.TOMLDecodeError:
        return bool(v) and "," not in v and "=" not in v
    return False


def parse_store_name(text: str) -> StoreName:
    """The parts of a store name (a name without suffixes is all ``study``)."""
    m = _PARTS.match(text)
    if m is None or not m["study"]:
        return StoreName(text)
    sets = tuple(_SET_SPLIT.split(m["sets"])) if m["sets"] else ()
    return StoreName(m["study"], m["budget"] or None, m["profile"] or None, sets)


def run_flags(text: str) -> str:
    """The ``roboaux study run`` flags (after the name) that store runs under ``text``."""
    name = parse_store_name(text)
    flags = [f"--budget {name.budget}"] if name.budget else []
    flags += [f"--profile {name.profile}"] if name.profile else []
    flags += [f"--set {shlex.quote(item)}" for item in name.sets]
    return " ".join(flags)
