"""Dotted-key overrides ("aux.losses", "norm.eps"), each value checked against its field's type."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import fields, is_dataclass, replace
from typing import Any, Literal, get_args, get_type_hints

from roboaux_lab.config.schema import ConfigError, RunConfig


def config_keys() -> list[str]:
    """Every dotted key an override may name."""
    return _keys(RunConfig)


def apply_overrides(cfg: RunConfig, overrides: Mapping[str, Any]) -> RunConfig:
    """Return cfg with dotted keys ("aux.losses", "seed") replaced; unknown keys raise."""
    for key, value in overrides.items():
        cfg = _set(cfg, key.split("."), value, key)
    return cfg


def _set(obj: Any, path: list[str], value: Any, full_key: str) -> Any:
    names = {f.name: f for f in fields(obj)}
    head = path[0]
    if head not in names:
        valid = [k for k in config_keys() if k.startswith(full_key.rsplit(".", 1)[0])] or config_keys()
        raise ConfigError(f"unknown config key {full_key!r}; valid: {', '.join(valid)}")
    hints = get_type_hints(type(obj))
    current = getattr(obj, head)
    if len(path) > 1:
        if not is_dataclass(current):
            raise ConfigError(f"config key {full_key!r}: {head!r} has no sub-keys")
        return replace(obj, **{head: _set(current, path[1:], value, full_key)})
    if is_dataclass(current):
        if not isinstance(value, Mapping):
            raise ConfigError(f"config key {full_key!r} is a section; give a table of its keys")
        prefix = full_key + "."
        return replace(obj, **{head: apply_overrides_section(current, value, prefix)})
    return replace(obj, **{head: _coerce(value, hints[head], full_key)})


def apply_overrides_section(section: Any, values: Mapping[str, Any], prefix: str) -> Any:
    for key, value in values.items():
        section = _set(section, key.split("."), value, prefix + key)
    return section


def _is_number(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v)


# plain field types: (accepts, what it must be, canonical form)
_SCALARS: dict[Any, tuple[Any, str, Any]] = {
    bool: (lambda v: isinstance(v, bool), "true or false", bool),
    int: (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer", int),
    float: (_is_number, "a finite number", float),
    str: (lambda v: isinstance(v, str), "a string", str),
}


def _coerce(value: Any, tp: Any, key: str) -> Any:
    """Check a plain-data value against a field's type; return it in canonical form."""
    origin = getattr(tp, "__origin__", None)
    if origin is Literal:
        choices = get_args(tp)
        if value not in choices:
            raise ConfigError(f"config key {key!r}: {value!r} is not one of {', '.join(map(str, choices))}")
        return value
    if tp in _SCALARS:
        accepts, what, canonical = _SCALARS[tp]
        if not accepts(value):
            raise ConfigError(f"config key {key!r} must be {what}, got {value!r}")
        return canonical(value)
    if origin is tuple:
        if isinstance(value, str):
            value = [value] if value else []
        if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"config key {key!r} must be a list of names, got {value!r}")
        return tuple(value)
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"config key {key!r} must be a table, got {value!r}")
        return dict(value)
    raise ConfigError(f"config key {key!r}: unsupported type {tp}")  # pragma: no cover


def from_dict(data: Mapping[str, Any]) -> RunConfig:
    """Rebuild a RunConfig from :meth:`RunConfig.to_dict` output (e.g. a stored config)."""
    plain = {k: v for k, v in data.items() if k != "schema_version"}
    return apply_overrides(RunConfig(), _flatten(plain))


def _flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    sections = {f.name for f in fields(RunConfig) if is_dataclass(f.default_factory)}  # type: ignore[arg-type]
    for k, v in d.items():
        if not prefix and k in sections and isinstance(v, Mapping):
            out.update({f"{k}.{kk}": vv for kk, vv in v.items()})
        else:
            out[prefix + k] = v
    return out


def _keys(tp: type) -> list[str]:
    out: list[str] = []
    hints = get_type_hints(tp)
    for f in fields(tp):
        sub = hints[f.name]
        if isinstance(sub, type) and dataclasses.is_dataclass(sub):
            out += [f"{f.name}.{k}" for k in _keys(sub)]
        else:
            out.append(f.name)
    return out
