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
    profile = "thesis"           # thesis, code, ... (roboaux_lab.config.PROFILES); default thesis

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
would give the same jobs (but for an arm whose normaliser cannot act: it shares the ``none`` job),
and every arm resolved with :func:`roboaux_lab.config.make_config`, so unknown config keys, loss
and normaliser names and out-of-range values fail here. Each error is a :class:`StudyError` that
names the file, the field and the valid choices. Command-line changes (``--budget``,
``--profile``, ``--set``) are :func:`roboaux_lab.studies.overriding.with_overrides`.

A file with a ``[search]`` table is a sweep (:mod:`roboaux_lab.studies.sweep`): :func:`study_files`
leaves it out and :func:`load_study` refuses it in one line that points to ``roboaux tune run``.
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from roboaux_lab.config import BUDGETS, PROFILES, ConfigError, NormConfig, make_config
from roboaux_lab.names import NORMALISER_NAMES
from roboaux_lab.studies.errors import StudyError
from roboaux_lab.studies.store_names import StoreName, set_text
from roboaux_lab.studies.validate import (
    choice_field,
    figures_field,
    name_field,
    overrides_field,
    parse_envs,
    parse_seeds,
    string_field,
)

FIELDS = ("name", "description", "figure", "envs", "seeds", "budget", "profile", "base", "arms")
ARM_FIELDS = ("label", "overrides")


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
    declared_profile: str | None = None
    """The file's profile (None: :attr:`profile`); ``--profile`` changes :attr:`profile` only."""
    sets: Mapping[str, Any] = field(default_factory=dict)
    """Command-line ``--set`` overrides of the base (flat dotted keys no arm sets)."""

    @property
    def store_name(self) -> str:
        """The study's name in the run store: ``NAME`` as the file declares it, with ``@BUDGET``,
        ``+PROFILE`` and ``[key=value,...]`` for each change on the command line, so that a smoke
        test, another profile or another base never mixes with the real runs
        (:mod:`roboaux_lab.studies.store_names`)."""
        return str(
            StoreName(
                self.name,
                self.budget if self.budget != self.declared_budget else None,
                self.profile if self.profile != (self.declared_profile or self.profile) else None,
                set_text(self.sets),
            )
        )

    def overrides(self, arm: Arm, env: str, seed: int) -> dict[str, Any]:
        """The make_config overrides of one job: base and ``--set``, the arm's, then env and seed."""
        return {**self.base, **self.sets, **arm.overrides, "env.id": env, "seed": seed}

    def to_json(self) -> str:
        """The spec as canonical JSON (stored with the study in the run store)."""
        data: dict[str, Any] = {
            "name": self.name,
            "source": self.source,
            "description": self.description,
            "figures": list(self.figures),
            "envs": list(self.envs),
            "seeds": list(self.seeds),
            "budget": self.budget,
            "declared_budget": self.declared_budget,
            "profile": self.profile,
            "base": dict(self.base),
            "arms": [{"label": a.label, "overrides": dict(a.overrides)} for a in self.arms],
        }
        if self.declared_profile not in (None, self.profile):  # absent when as declared, as before
            data["declared_profile"] = self.declared_profile
        if self.sets:
            data["sets"] = dict(self.sets)
        return json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)


# --- finding and loading files ------------------------------------------------------------------


def study_files(studies_dir: Path) -> list[Path]:
    """The study files in a folder, sorted by name; sweeps (files with ``[search]``) are left out:
    ``roboaux tune`` runs those (:mod:`roboaux_lab.studies.sweep`)."""
    files = sorted(studies_dir.glob("*.toml")) if studies_dir.is_dir() else []
    return [p for p in files if not is_sweep_file(p)]


def is_sweep_file(path: Path) -> bool:
    """Whether a TOML file holds a sweep (a ``[search]`` table); an unreadable file is no sweep, so
    ``study list`` still shows it as an invalid study."""
    try:
        return is_sweep(tomllib.loads(path.read_text()))
    except (tomllib.TOMLDecodeError, OSError, UnicodeDecodeError):
        return False


def is_sweep(data: Mapping[str, Any]) -> bool:
    return "search" in data


def resolve_study(name_or_path: str | Path, studies_dir: Path) -> Path:
    """A study's file: ``studies_dir/NAME.toml``, or the path itself if it names a file.

    Raises:
        StudyError: No such study; the message lists the studies in ``studies_dir``.
    """
    return resolve_file(name_or_path, studies_dir, "study", study_files)


def resolve_file(
    name_or_path: str | Path, studies_dir: Path, kind: str, listed: Callable[[Path], list[Path]]
) -> Path:
    """``studies_dir/NAME.toml`` or the path itself; else a StudyError naming the ``kind``s that
    ``listed`` finds there (study files or sweep files)."""
    text = str(name_or_path)
    path = Path(text)
    if path.suffix == ".toml" or "/" in text or path.is_file():
        if not path.is_file():
            raise StudyError(f"no {kind} file {text}")
        return path
    candidate = studies_dir / f"{text}.toml"
    if candidate.is_file():
        return candidate
    names = ", ".join(p.stem for p in listed(studies_dir)) or f"none in {studies_dir}"
    raise StudyError(f"unknown {kind} {text!r}; valid: {names} (or the path to a .toml {kind} file)")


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
    if is_sweep(data):
        raise StudyError(
            f"{source}: a sweep ([search]), not a study: run it with `roboaux tune run {stem or source}` "
            "(tune status, tune best, report tune)"
        )
    unknown = [k for k in data if k not in FIELDS]
    if unknown:
        raise StudyError(f"{source}: unknown field {unknown[0]!r}; valid: {', '.join(FIELDS)}")
    for key in ("envs", "seeds", "arms"):
        if key not in data:
            raise StudyError(f"{source}: missing field {key!r}")
    name = name_field(data.get("name", stem), source, stem)
    budget = choice_field(data.get("budget", "full"), BUDGETS, f"{source}: budget", "budget")
    profile = choice_field(data.get("profile", "thesis"), PROFILES, f"{source}: profile", "profile")
    spec = StudySpec(
        name=name,
        source=source,
        description=string_field(data.get("description", ""), f"{source}: description"),
        figures=figures_field(data.get("figure", ()), f"{source}: figure"),
        envs=parse_envs(data["envs"], f"{source}: envs"),
        seeds=parse_seeds(data["seeds"], f"{source}: seeds"),
        budget=budget,
        profile=profile,
        base=overrides_field(data.get("base", {}), f"{source}: base"),
        arms=_arms(data["arms"], source),
        declared_budget=budget,
        declared_profile=profile,
    )
    check_arms(spec, source)
    return spec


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
        label = string_field(item["label"], f"{where}.label").strip()
        if not label:
            raise StudyError(f"{where}.label: must not be empty")
        taken = [a.label for a in arms]
        if label in taken:
            raise StudyError(
                f"{where}.label: {label!r} is already the label of arms[{taken.index(label)}]; "
                "labels must be unique"
            )
        arms.append(Arm(label, overrides_field(item.get("overrides", {}), f"{where}.overrides")))
    return tuple(arms)


def check_arms(spec: StudySpec, where: str) -> None:
    """Resolve base and every arm with make_config; two arms may give the same jobs only where one
    asks for a normaliser that cannot act on its config (it runs the ``none`` job: see
    :func:`roboaux_lab.config.canonical_names`)."""
    env, seed = spec.envs[0], spec.seeds[0]
    try:
        make_config(
            profile=spec.profile, budget=spec.budget, overrides={**spec.base, **spec.sets, "env.id": env}
        )
    except ConfigError as e:
        raise StudyError(f"{where}: base: {e}") from None
    seen: dict[str, int] = {}
    for i, arm in enumerate(spec.arms):
        try:
            cfg = make_config(
                profile=spec.profile, budget=spec.budget, overrides=spec.overrides(arm, env, seed)
            )
        except ConfigError as e:
            raise StudyError(f"{where}: arms[{i}].overrides (arm {arm.label!r}): {e}") from None
        key = cfg.config_hash()
        if key in seen:
            j = seen[key]
            asked = {asked_normaliser(spec, a) for a in (arm, spec.arms[j])}
            if cfg.norm.name == "none" and len(asked) == 2:
                continue  # e.g. "initial, no aux" is the job of "none, no aux": one job, two cells
            raise StudyError(
                f"{where}: arms[{i}] ({arm.label!r}) gives the same jobs as arms[{j}] "
                f"({spec.arms[j].label!r}); give each arm different overrides"
            )
        seen[key] = i


def asked_normaliser(spec: StudySpec, arm: Arm) -> str:
    """The normaliser an arm asks for (its overrides, the base, else the profile's default), before
    a normaliser that cannot act becomes ``none``."""
    overrides = spec.overrides(arm, spec.envs[0], spec.seeds[0])
    default = PROFILES[spec.profile].get("norm.name", NormConfig().name)
    return NORMALISER_NAMES.resolve(str(overrides.get("norm.name", default)))
