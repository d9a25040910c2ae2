"""The parts of a sweep file beyond a study's: ``[search]`` distributions, ``[objective]``,
``[sampler]``, ``[pruner]`` and ``[[enqueue]]``, each validated into a frozen value.

Every error is a :class:`StudyError` that names the file, the field and the valid choices, in one
line (see :mod:`roboaux_lab.studies.sweep` for the format).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from roboaux_lab.studies.errors import StudyError
from roboaux_lab.studies.validate import overrides_field, string_field

KINDS = ("float", "int", "categorical")
KIND_FIELDS = {
    "float": ("type", "low", "high", "log"),
    "int": ("type", "low", "high", "step", "log"),
    "categorical": ("type", "choices"),
}
AGGREGATES = ("mean", "iqm")
OBJECTIVE_FIELDS = ("key", "last", "aggregate", "normalise", "baseline")
DIRECTIONS = ("maximize", "minimize")
# Every setting is passed to Optuna explicitly: its defaults moved between versions (Optuna 5 made
# TPE multivariate and constant-liar by default), and a sweep must mean the same on every install.
SAMPLERS: dict[str, dict[str, Any]] = {
    "tpe": {
        "seed": 0,
        "multivariate": True,
        "constant_liar": True,
        "n_startup_trials": 10,
        "n_ei_candidates": 24,
    },
    "random": {"seed": 0},
}
# median's compare: "current" judges a trial by its value at this step (roboaux_lab.tune.pruners:
# a noisy RL curve's early spike keeps every trial alive under Optuna's "best" so far).
PRUNERS: dict[str, dict[str, Any]] = {
    "median": {
        "n_startup_trials": 5,
        "n_warmup_steps": 0,
        "interval_steps": 1,
        "n_min_trials": 1,
        "compare": "current",
    },
    "hyperband": {"min_resource": 1, "max_resource": "auto", "reduction_factor": 3},
    "none": {},
}
# the least value of each integer setting (bool settings are checked as bools)
_MINIMA = {"n_startup_trials": 0, "n_warmup_steps": 0, "interval_steps": 1, "n_min_trials": 1,
           "min_resource": 1, "reduction_factor": 2, "n_ei_candidates": 1, "seed": 0}  # fmt: skip
# the string settings and their choices
_CHOICES = {"compare": ("current", "best")}
DEFAULT_KEY = "rollout/return_history"
NO_AUX: dict[str, Any] = {"aux.losses": [], "aux.weights": {}}
"""The default baseline: the base without aux losses (and so without their weights)."""


@dataclass(frozen=True, slots=True)
class Dist:
    """One search dimension: a config key and its distribution."""

    key: str
    kind: str
    """float, int or categorical."""
    low: float | int | None = None
    high: float | int | None = None
    log: bool = False
    step: int | None = None
    """int only (1 unless given); Optuna forbids a step with log."""
    choices: tuple[Any, ...] = ()

    def contains(self, value: Any) -> bool:
        if self.kind == "categorical":
            return any(value == c and type(value) is type(c) for c in self.choices)
        if isinstance(value, bool) or not isinstance(value, int | float):
            return False
        if self.kind == "int" and not isinstance(value, int):
            return False
        assert self.low is not None and self.high is not None
        inside = self.low <= value <= self.high
        return inside and (self.kind != "int" or (value - int(self.low)) % (self.step or 1) == 0)

    def describe(self) -> str:
        if self.kind == "categorical":
            return f"one of {', '.join(map(repr, self.choices))}"
        extra = " (log)" if self.log else (f" step {self.step}" if self.step not in (None, 1) else "")
        return f"{self.kind} in [{self.low:g}, {self.high:g}]{extra}"

    def corners(self) -> tuple[Any, ...]:
        """The values whose configs are checked at load: the bounds, or every choice."""
        return self.choices if self.kind == "categorical" else (self.low, self.high)

    def to_dict(self) -> dict[str, Any]:
        if self.kind == "categorical":
            return {"type": self.kind, "choices": list(self.choices)}
        out: dict[str, Any] = {"type": self.kind, "low": self.low, "high": self.high, "log": self.log}
        return out | ({"step": self.step} if self.kind == "int" else {})


@dataclass(frozen=True, slots=True)
class Objective:
    key: str = DEFAULT_KEY
    """The per-epoch metric the trials are scored on."""
    last: int = 1
    """A job's score: the mean of its last ``last`` stored epochs (1: the final epoch)."""
    aggregate: str = "mean"
    """mean (over envs of the seed means) or iqm (over every env x seed score)."""
    normalise: bool = False
    """Score each env relative to the no-aux baseline: (score - B) / |B|."""
    baseline: Mapping[str, Any] = field(default_factory=lambda: dict(NO_AUX))
    """Overrides of the base that give the no-aux reference jobs (run first, always)."""


@dataclass(frozen=True, slots=True)
class Settings:
    """A sampler or pruner: its name and every setting, defaults filled in."""

    name: str
    settings: Mapping[str, Any]


@dataclass(frozen=True, slots=True)
class Enqueued:
    label: str
    params: Mapping[str, Any]
    """A value for every search key."""


def parse_dist(key: str, value: Any, where: str) -> Dist:
    if not isinstance(value, Mapping):
        raise StudyError(f'{where}: must be a table such as {{ type = "float", low = 0.1, high = 10 }}')
    kind = value.get("type")
    if kind not in KINDS:
        raise StudyError(f"{where}.type: unknown distribution {kind!r}; valid: {', '.join(KINDS)}")
    unknown = [k for k in value if k not in KIND_FIELDS[kind]]
    if unknown:
        valid = ", ".join(KIND_FIELDS[kind])
        raise StudyError(f"{where}: unknown field {unknown[0]!r}; valid for {kind}: {valid}")
    return _categorical(key, value, where) if kind == "categorical" else _numeric(key, kind, value, where)


def _categorical(key: str, value: Mapping[str, Any], where: str) -> Dist:
    choices = value.get("choices")
    if not isinstance(choices, list) or not choices:
        raise StudyError(f"{where}.choices: must be a non-empty list, got {choices!r}")
    if not all(isinstance(c, str | int | float | bool) for c in choices):
        raise StudyError(f"{where}.choices: must be strings, numbers or booleans (Optuna's categorical)")
    if len({(type(c), c) for c in choices}) != len(choices):
        raise StudyError(f"{where}.choices: a choice is listed twice: {choices!r}")
    return Dist(key, "categorical", choices=tuple(choices))


def _numeric(key: str, kind: str, value: Mapping[str, Any], where: str) -> Dist:
    number, what = (int, "an integer") if kind == "int" else (int | float, "a number")
    for bound in ("low", "high"):
        if bound not in value:
            raise StudyError(f"{where}: missing field {bound!r}")
        v = value[bound]
        if isinstance(v, bool) or not isinstance(v, number) or not math.isfinite(v):
            raise StudyError(f"{where}.{bound}: must be {what}, got {v!r}")
    low, high, log = value["low"], value["high"], value.get("log", False)
    if not isinstance(log, bool):
        raise StudyError(f"{where}.log: must be true or false, got {log!r}")
    if low >= high:
        raise StudyError(f"{where}: low {low!r} must be below high {high!r}")
    if log and low <= 0:
        raise StudyError(f"{where}: log needs low > 0, got low {low!r}")
    if kind == "float":
        return Dist(key, kind, float(low), float(high), log)
    step = value.get("step", 1)
    if isinstance(step, bool) or not isinstance(step, int) or step < 1:
        raise StudyError(f"{where}.step: must be an integer >= 1, got {step!r}")
    if log and step != 1:
        raise StudyError(f"{where}: step and log cannot be combined (Optuna's IntDistribution)")
    if (high - low) % step:
        raise StudyError(f"{where}: high - low ({high - low}) must be a multiple of step {step}")
    return Dist(key, kind, low, high, log, step)


def parse_objective(value: Any, where: str, envs: int) -> Objective:
    if not isinstance(value, Mapping):
        raise StudyError(f"{where}: must be a table ([objective]), got {value!r}")
    unknown = [k for k in value if k not in OBJECTIVE_FIELDS]
    if unknown:
        raise StudyError(f"{where}: unknown field {unknown[0]!r}; valid: {', '.join(OBJECTIVE_FIELDS)}")
    key = string_field(value.get("key", DEFAULT_KEY), f"{where}.key")
    last = value.get("last", 1)
    if isinstance(last, bool) or not isinstance(last, int) or last < 1:
        raise StudyError(f"{where}.last: must be an integer >= 1, got {last!r}")
    aggregate = value.get("aggregate", "mean")
    if aggregate not in AGGREGATES:
        valid = ", ".join(AGGREGATES)
        raise StudyError(f"{where}.aggregate: unknown aggregate {aggregate!r}; valid: {valid}")
    normalise = value.get("normalise", envs > 1)
    if not isinstance(normalise, bool):
        raise StudyError(f"{where}.normalise: must be true or false, got {normalise!r}")
    baseline = overrides_field(value.get("baseline", dict(NO_AUX)), f"{where}.baseline")
    return Objective(key, last, aggregate, normalise, baseline)


def parse_settings(value: Any, where: str, table: Mapping[str, Mapping[str, Any]], what: str) -> Settings:
    """A ``[sampler]`` or ``[pruner]`` table: a known name and its settings, defaults filled in."""
    if isinstance(value, str):
        value = {"name": value}
    if not isinstance(value, Mapping):
        raise StudyError(f"{where}: must be a table with a name, got {value!r}")
    name = value.get("name")
    if not isinstance(name, str) or name not in table:
        raise StudyError(f"{where}.name: unknown {what} {name!r}; valid: {', '.join(table)}")
    defaults = table[name]
    settings = dict(defaults)
    for k, v in value.items():
        if k == "name":
            continue
        if k not in defaults:
            valid = ", ".join(defaults) or "none"
            raise StudyError(f"{where}: unknown setting {k!r} of the {name} {what}; valid: {valid}")
        settings[k] = _setting(k, v, defaults[k], f"{where}.{k}")
    if name == "hyperband" and settings["max_resource"] != "auto":
        if settings["max_resource"] <= settings["min_resource"]:
            raise StudyError(f"{where}.max_resource: must be above min_resource {settings['min_resource']}")
    return Settings(name, settings)


def _setting(key: str, value: Any, default: Any, where: str) -> Any:
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise StudyError(f"{where}: must be true or false, got {value!r}")
        return value
    if key == "max_resource" and value == "auto":
        return value
    if key in _CHOICES:
        if value not in _CHOICES[key]:
            raise StudyError(f"{where}: unknown {key} {value!r}; valid: {', '.join(_CHOICES[key])}")
        return value
    least = _MINIMA.get(key, 1)
    if isinstance(value, bool) or not isinstance(value, int) or value < least:
        extra = ' or "auto"' if key == "max_resource" else ""
        raise StudyError(f"{where}: must be an integer >= {least}{extra}, got {value!r}")
    return value


def parse_enqueue(
    value: Any, where: str, search: tuple[Dist, ...], defaults: Mapping[str, Any]
) -> tuple[Enqueued, ...]:
    """``[[enqueue]]``: labelled trials to run first; a search key left out takes its base value."""
    if not isinstance(value, list):
        raise StudyError(f"{where}: must be a list of tables ([[enqueue]]), got {value!r}")
    dists = {d.key: d for d in search}
    out: list[Enqueued] = []
    for i, item in enumerate(value):
        at = f"{where}[{i}]"
        if not isinstance(item, Mapping):
            raise StudyError(f"{at}: must be a table with label and params, got {item!r}")
        unknown = [k for k in item if k not in ("label", "params")]
        if unknown:
            raise StudyError(f"{at}: unknown field {unknown[0]!r}; valid: label, params")
        label = string_field(item.get("label", ""), f"{at}.label").strip()
        if not label:
            raise StudyError(f"{at}.label: missing or empty; give each enqueued trial a label")
        if label in [e.label for e in out]:
            raise StudyError(f"{at}.label: {label!r} is already the label of another; labels must be unique")
        params = item.get("params", {})
        if not isinstance(params, Mapping):
            raise StudyError(f"{at}.params: must be a table of search keys, got {params!r}")
        full: dict[str, Any] = {}
        for key, dist in dists.items():
            v = params.get(key, defaults.get(key))
            if not dist.contains(v):
                src = "" if key in params else f" (the base's value; give {key!r} in params)"
                raise StudyError(f"{at}.params: {key!r} = {v!r}{src} is outside {dist.describe()}")
            full[key] = float(v) if dist.kind == "float" else v
        extra = [k for k in params if k not in dists]
        if extra:
            raise StudyError(f"{at}.params: {extra[0]!r} is not a search key; valid: {', '.join(dists)}")
        out.append(Enqueued(label, full))
    return tuple(out)
