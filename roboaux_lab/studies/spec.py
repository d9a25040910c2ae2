"""Study files: one thesis experiment as plain data (TOML), validated in full when it is loaded.

A study names envs, arms (a label and config overrides), seeds, a budget and a fidelity profile;
:func:`roboaux_lab.studies.expand` turns it into jobs. Only ``envs``, ``seeds`` and ``arms`` are
required::

    name = "individual-losses"   # optional; must equal the file name without .toml
    description = "..."
    figure = "figure5"           # or a list: ["figure6", "figure7"]
    envs = ["Ant-v5", "HalfCheetah-v5"]
    seeds = [0, 1, 2]
    budget = "full"              # full | quick | smoke (roboaux_lab.config.BUDGETS); default full
    profile = "thesis"           # thesis | code (roboaux_lab.config.PROFILES); default thesis

    [base]                       # config overrides applied to every arm (dotted keys)
    "loop.eval_every" = 10

    [[arms]]
    label = "no aux"
    overrides = { "aux.losses" = [] }

    [[arms]]
    label = "caus"
    overrides = { "aux.losses" = ["caus"], "aux.apply_to" = "critic" }

Overrides are the dotted keys of :func:`roboaux_lab.config.config_keys`; nested TOML tables
(``[arms.overrides.aux]``) mean the same. ``env.id``, ``seed``, ``budget`` and
``fidelity.profile`` belong to the study's own fields and may not be overridden.

Everything is checked at load, before anything runs: unknown fields and wrong types, env ids
(against gymnasium's registry, without building an env), duplicate seeds and arm labels, arms that
would give the same jobs, and every arm resolved with :func:`roboaux_lab.config.make_config`, so
unknown config keys, loss and normaliser names and out-of-range values fail here. Each error is a
:class:`StudyError` that names the file, the field and the valid choices.
"""

from __future__ import annotations

import json
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from roboaux_lab.config import BUDGETS, PROFILES, ConfigError, config_keys, make_config
from roboaux_lab.studies.errors import StudyError

FIELDS = ("name", "description", "figure", "envs", "seeds", "budget", "profile", "base", "arms")
ARM_FIELDS = ("label", "overrides")
RESERVED = {"env.id": "envs", "seed": "seeds", "budget": "budget", "fidelity.profile": "profile"}
"""Config keys that a study sets through its own fields (key -> field)."""
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")  # no "@": the store adds "@budget"


@dataclass(frozen=True, slots=True)
class Arm:
    label: str
    """Unique within the study; reports use it as the curve's name ("no aux", "caus")."""
    overrides: Mapping[str, Any]
    """Flat dotted config keys -> values."""


@dataclass(frozen=True, slots=True)
class StudySpec:
    name: str
    source: str
    """Where it was read from, as error messages name it (e.g. studies/individual-losses.toml)."""
    description: str
    figures: tuple[str, ...]
    envs: tuple[str, ...]
    seeds: tuple[int, ...]
    budget: str
    profile: str
    base: Mapping[str, Any]
    """Flat dotted config keys applied to every arm, before the arm's own."""
    arms: tuple[Arm, ...]
    declared_budget: str
    """The file's budget; a command-line ``--budget`` changes :attr:`budget` only."""

    @property
    def store_name(self) -> str:
        """The study's name in the run store: ``NAME``, or ``NAME@BUDGET`` for another budget than
        the file's, so that a smoke test never mixes with the real runs."""
        return self.name if self.budget == self.declared_budget else f"{self.name}@{self.budget}"

    def overrides(self, arm: Arm, env: str, seed: int) -> dict[str, Any]:
        """The make_config overrides of one job: base, then the arm's, then env and seed."""
        return {**self.base, **arm.overrides, "env.id": env, "seed": seed}

    def to_json(self) -> str:
        """The spec as canonical JSON (stored with the study in the run store)."""
        data = {
            "name": self.name, "source": self.source, "description": self.description,
            "figures": list(self.figures), "envs": list(self.envs), "seeds": list(self.seeds),
            "budget": self.budget, "declared_budget": self.declared_budget, "profile": self.profile,
            "base": dict(self.base), "arms": [{"label": a.label, "overrides": dict(a.overrides)} for a in self.arms],
        }
        return json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)


# --- finding and loading files ------------------------------------------------------------------


def study_files(studies_dir: Path) -> list[Path]:
    """The study files in a folder, sorted by name."""
    return sorted(studies_dir.glob("*.toml")) if studies_dir.is_dir() else []


def resolve_study(name_or_path: str | Path, studies_dir: Path) -> Path:
    """A study's file: ``studies_dir/NAME.toml``, or the path itself if it names a file.

    Raises:
        StudyError: No such study; the message lists the studies in ``studies_dir``.
    """
    text = str(name_or_path)
    path = Path(text)
    if path.suffix == ".toml" or "/" in text or path.is_file():
        if not path.is_file():
            raise StudyError(f"no study file {text}")
        return path
    candidate = studies_dir / f"{text}.toml"
    if candidate.is_file():
        return candidate
    names = ", ".join(p.stem for p in study_files(studies_dir)) or f"none in {studies_dir}"
    raise StudyError(f"unknown study {text!r}; valid: {names} (or the path to a .toml study file)")


def load_study(name_or_path: str | Path, studies_dir: Path = Path("studies")) -> StudySpec:
    """Read and validate a study file (see the module docstring for the schema).

    Args:
        name_or_path: A study name from ``studies_dir`` or a path to a study file.
        studies_dir: Where study names are looked up.

    Raises:
        StudyError: The file is missing or invalid; the message names the file and the field.
    """
    path = resolve_study(name_or_path, studies_dir)
    source = _display(path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise StudyError(f"{source}: invalid TOML: {e}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise StudyError(f"{source}: cannot read: {e}") from None
    return parse_study(data, source=source, stem=path.stem)


def _display(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def parse_study(data: Mapping[str, Any], *, source: str, stem: str | None = None) -> StudySpec:
    """Validate plain data (a parsed study file) into a :class:`StudySpec`.

    Args:
        data: The parsed TOML.
        source: How errors name the file.
        stem: The file name without ``.toml``: the default name, which ``name`` must equal.
    """
    unknown = [k for k in data if k not in FIELDS]
    if unknown:
        raise StudyError(f"{source}: unknown field {unknown[0]!r}; valid: {', '.join(FIELDS)}")
    for key in ("envs", "seeds", "arms"):
        if key not in data:
            raise StudyError(f"{source}: missing field {key!r}")
    name = _name(data.get("name", stem), source, stem)
    budget = _choice(data.get("budget", "full"), BUDGETS, f"{source}: budget", "budget")
    spec = StudySpec(
        name=name,
        source=source,
        description=_string(data.get("description", ""), f"{source}: description"),
        figures=_figures(data.get("figure", ()), f"{source}: figure"),
        envs=parse_envs(data["envs"], f"{source}: envs"),
        seeds=parse_seeds(data["seeds"], f"{source}: seeds"),
        budget=budget,
        profile=_choice(data.get("profile", "thesis"), PROFILES, f"{source}: profile", "profile"),
        base=_overrides(data.get("base", {}), f"{source}: base"),
        arms=_arms(data["arms"], source),
        declared_budget=budget,
    )
    check_arms(spec, source)
    return spec


def with_overrides(
    spec: StudySpec,
    *,
    envs: Sequence[str] | None = None,
    seeds: Sequence[int] | None = None,
    budget: str | None = None,
) -> StudySpec:
    """The study with envs, seeds or budget replaced from the command line, validated again.

    Raises:
        StudyError: An unknown env or budget, a bad seed list, or an arm the new budget breaks.
    """
    out = replace(
        spec,
        envs=parse_envs(list(envs), "--env") if envs is not None else spec.envs,
        seeds=parse_seeds(list(seeds), "--seeds") if seeds is not None else spec.seeds,
        budget=_choice(budget, BUDGETS, "--budget", "budget") if budget is not None else spec.budget,
    )
    if out.budget != spec.budget:
        check_arms(out, f"{spec.source} with --budget {out.budget}")
    return out


# --- field validators ---------------------------------------------------------------------------


def _name(value: Any, source: str, stem: str | None) -> str:
    where = f"{source}: name"
    if value is None:
        raise StudyError(f"{source}: missing field 'name'")
    name = _string(value, where)
    if not _NAME.match(name):
        raise StudyError(f"{where}: {name!r} must be letters, digits, '-', '_' or '.'")
    if stem is not None and name != stem:
        raise StudyError(f"{where}: {name!r} differs from the file name {stem + '.toml'!r}; make them equal")
    return name


def _string(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise StudyError(f"{where}: must be a string, got {value!r}")
    return value


def _choice(value: Any, choices: Mapping[str, Any], where: str, what: str) -> str:
    if not isinstance(value, str) or value not in choices:
        raise StudyError(f"{where}: unknown {what} {value!r}; valid: {', '.join(choices)}")
    return value


def _figures(value: Any, where: str) -> tuple[str, ...]:
    items = [value] if isinstance(value, str) else value
    if not isinstance(items, list | tuple) or not all(isinstance(v, str) and v for v in items):
        raise StudyError(f"{where}: must be a string or a list of strings (e.g. \"figure5\"), got {value!r}")
    return tuple(items)


def parse_envs(value: Any, where: str) -> tuple[str, ...]:
    """A non-empty list of distinct gymnasium env ids, each known to gymnasium's registry."""
    if not isinstance(value, list | tuple) or not value or not all(isinstance(v, str) for v in value):
        raise StudyError(f"{where}: must be a non-empty list of gymnasium env ids, got {value!r}")
    for i, env_id in enumerate(value):
        if env_id in value[:i]:
            raise StudyError(f"{where}[{i}]: {env_id!r} is listed twice")
        try:
            check_env(env_id)
        except ValueError as e:  # EnvError
            raise StudyError(f"{where}[{i}]: {e}") from None
    return tuple(value)


def check_env(env_id: str) -> None:
    """Check an env id against gymnasium's registry without building the env.

    Raises:
        roboaux_lab.agent.envs.EnvError: Unknown id; the message suggests close ids.
    """
    import gymnasium as gym

    try:
        gym.spec(env_id)
    except Exception:
        from roboaux_lab.agent.envs import make_env

        make_env(env_id)  # an unknown id fails in gym.spec, before any env is built, with suggestions
        raise


def parse_seeds(value: Any, where: str) -> tuple[int, ...]:
    """A non-empty list of distinct integer seeds >= 0."""
    ok = isinstance(value, list | tuple) and value and all(
        isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in value)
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


def _arms(value: Any, source: str) -> tuple[Arm, ...]:
    if not isinstance(value, list) or not value:
        raise StudyError(f"{source}: arms: must be a non-empty list of tables ([[arms]]), got {value!r}")
    arms: list[Arm] = []
    for i, item in enumerate(value):
        where = f"{source}: arms[{i}]"
        if not isinstance(item, Mapping):
            raise StudyError(f"{where}: must be a table with label and overrides, got {item!r}")
        unknown = [k for k in item if k not in ARM_FIELDS]
        if unknown:
            raise StudyError(f"{where}: unknown field {unknown[0]!r}; valid: {', '.join(ARM_FIELDS)}")
        if "label" not in item:
            raise StudyError(f"{where}: missing field 'label'")
        label = _string(item["label"], f"{where}.label").strip()
        if not label:
            raise StudyError(f"{where}.label: must not be empty")
        taken = [a.label for a in arms]
        if label in taken:
            raise StudyError(f"{where}.label: {label!r} is already the label of arms[{taken.index(label)}]; "
                             "labels must be unique")
        arms.append(Arm(label, _overrides(item.get("overrides", {}), f"{where}.overrides")))
    return tuple(arms)


def _overrides(value: Any, where: str) -> dict[str, Any]:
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


def check_arms(spec: StudySpec, where: str) -> None:
    """Resolve base and every arm with make_config; two arms may not give the same jobs."""
    env, seed = spec.envs[0], spec.seeds[0]
    try:
        make_config(profile=spec.profile, budget=spec.budget, overrides={**spec.base, "env.id": env})
    except ConfigError as e:
        raise StudyError(f"{where}: base: {e}") from None
    seen: dict[str, int] = {}
    for i, arm in enumerate(spec.arms):
        try:
            cfg = make_config(profile=spec.profile, budget=spec.budget, overrides=spec.overrides(arm, env, seed))
        except ConfigError as e:
            raise StudyError(f"{where}: arms[{i}].overrides (arm {arm.label!r}): {e}") from None
        key = cfg.config_hash()
        if key in seen:
            j = seen[key]
            raise StudyError(f"{where}: arms[{i}] ({arm.label!r}) gives the same jobs as arms[{j}] "
                             f"({spec.arms[j].label!r}); give each arm different overrides")
        seen[key] = i
