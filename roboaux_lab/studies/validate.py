"""Validators of study-file fields; each raises a :class:`StudyError` naming where the value came from.

``where`` is how the message names the field: ``studies/x.toml: seeds`` for a file, ``--seeds`` for
the command line.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from roboaux_lab.config import config_keys
from roboaux_lab.env_ids import env_spec
from roboaux_lab.studies.errors import StudyError

RESERVED = {"env.id": "envs", "seed": "seeds", "budget": "budget", "fidelity.profile": "profile"}
"""Config keys that a study sets through its own fields (key -> field)."""
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")  # no "@": the store adds "@budget"


def name_field(value: Any, source: str, stem: str | None) -> str:
    where = f"{source}: name"
    if value is None:
        raise StudyError(f"{source}: missing field 'name'")
    name = string_field(value, where)
    if not _NAME.match(name):
        raise StudyError(f"{where}: {name!r} must be letters, digits, '-', '_' or '.'")
    if stem is not None and name != stem:
        raise StudyError(f"{where}: {name!r} differs from the file name {stem + '.toml'!r}; make them equal")
    return name


def string_field(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise StudyError(f"{where}: must be a string, got {value!r}")
    return value


def choice_field(value: Any, choices: Mapping[str, Any], where: str, what: str) -> str:
    if not isinstance(value, str) or value not in choices:
        raise StudyError(f"{where}: unknown {what} {value!r}; valid: {', '.join(choices)}")
    return value


def figures_field(value: Any, where: str) -> tuple[str, ...]:
    items = [value] if isinstance(value, str) else value
    if not isinstance(items, list | tuple) or not all(isinstance(v, str) and v for v in items):
        raise StudyError(f'{where}: must be a string or a list of strings (e.g. "figure5"), got {value!r}')
    return tuple(items)


def parse_envs(value: Any, where: str) -> tuple[str, ...]:
    """A non-empty list of distinct gymnasium env ids, each known to gymnasium's registry."""
    if not isinstance(value, list | tuple) or not value or not all(isinstance(v, str) for v in value):
        raise StudyError(f"{where}: must be a non-empty list of gymnasium env ids, got {value!r}")
    for i, env_id in enumerate(value):
        at = where if where.startswith("--") else f"{where}[{i}]"  # a flag has no list index
        if env_id in value[:i]:
            raise StudyError(f"{at}: {env_id!r} is listed twice")
        try:
            check_env(env_id)
        except ValueError as e:  # EnvError
            raise StudyError(f"{at}: {e}") from None
    return tuple(value)


def check_env(env_id: str) -> None:
    """Check an env id against gymnasium's registry without building the env.

    Raises:
        roboaux_lab.env_ids.EnvError: Unknown id; the message suggests close ids.
    """
    env_spec(env_id)


def parse_seeds(value: Any, where: str) -> tuple[int, ...]:
    """A non-empty list of distinct integer seeds >= 0."""
    ok = (
        isinstance(value, list | tuple)
        and value
        and all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in value)
    )
    if not ok:
        raise StudyError(f"{where}: must be a non-empty list of integers >= 0, got {value!r}")
    dup = [v for i, v in enumerate(value) if v in value[:i]]
    if dup:
        raise StudyError(f"{where}: seed {dup[0]} is listed twice")
    return tuple(value)


def parse_seed_text(text: str) -> list[int]:
    """Command-line seeds: ``0,1,2``, ``0-4`` (inclusive) or a mix (``0-2,7``)."""
    out: list[int] = []
    for part in (p.strip() for p in text.split(",")):
        lo, sep, hi = part.partition("-")
        if not (lo.isdigit() and (not sep or hi.isdigit())) or (sep and int(hi) < int(lo)):
            raise StudyError(f"--seeds: expected integers like 0,1,2 or 0-4, got {text!r}")
        out += list(range(int(lo), int(hi) + 1)) if sep else [int(lo)]
    return out


def overrides_field(value: Any, where: str) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise StudyError(f"{where}: must be a table of dotted config keys, got {value!r}")
    flat = flatten_overrides(value)
    for key in flat:
        if key in RESERVED:
            raise StudyError(f"{where}: {key!r} is set by the study's {RESERVED[key]!r} field, not here")
    return flat


def flatten_overrides(values: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested tables to dotted keys, stopping at config fields (``env.kwargs`` stays a table)."""
    leaves = set(config_keys())
    out: dict[str, Any] = {}
    for key, value in values.items():
        full = prefix + str(key)
        if full not in leaves and isinstance(value, Mapping) and value:
            out.update(flatten_overrides(value, full + "."))
        else:
            out[full] = value
    return out
