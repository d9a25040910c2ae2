"""Sweep files: a search over config keys, tuned with Optuna, as plain data (TOML) validated on load.

A sweep has a study's fields (name, description, envs, seeds, budget, profile, base) and, instead of
arms, a search; every trial is one job per (env, seed), the sweep's base with the trial's values::

    name = "tune-aux-weights"
    envs = ["HalfCheetah-v5", "Humanoid-v5"]
    seeds = [0, 1, 2]
    budget = "quick"
    trials = 40
    direction = "maximize"               # or minimize

    [base]
    "aux.losses" = ["caus", "repeat", "tc"]

    [search]                             # config key -> distribution
    "aux.weights.caus" = { type = "float", low = 0.05, high = 20.0, log = true }
    "net.width" = { type = "int", low = 32, high = 256, step = 32 }
    "norm.name" = { type = "categorical", choices = ["clip", "continuous"] }

    [objective]
    key = "rollout/return_history"       # a job's score: its final epoch's value (mean of `last`)
    last = 1
    aggregate = "mean"                   # mean (over envs of the seed means) | iqm (env x seed)
    normalise = true                     # default: true with several envs: (score - B) / |B|
    baseline = { "aux.losses" = [] }     # the no-aux reference (default: no losses, no weights)

    [sampler]                            # every setting explicit: Optuna's defaults changed
    name = "tpe"                         # tpe | random
    seed = 0
    multivariate = true
    constant_liar = true
    n_startup_trials = 10

    [pruner]
    name = "median"                      # median | hyperband | none
    n_warmup_steps = 10
    compare = "current"                  # this step's value vs the median | best (Optuna's: best so far)

    [[enqueue]]                          # run first, as references
    label = "defaults"
    params = {}                          # a search key left out takes the base's value

Search keys are the dotted keys of :func:`roboaux_lab.config.config_keys` (not ``env.id``,
``seed``, ``budget``, ``fidelity.profile``: the sweep's own fields) and ``aux.weights.LOSS`` for a
loss of the base's ``aux.losses``. Checked at load: every field as in study files, each
distribution (low < high, log needs low > 0, int steps), the sampler and pruner names and settings,
enqueued values inside the search, and the config at each bound (or choice) of each key and of the
baseline resolved with :func:`roboaux_lab.config.make_config`. Each error is one line naming the
file, the field and the valid choices. The no-aux baseline always runs first: it is the reference
of ``tune best`` and, when normalising, of the objective.
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from roboaux_lab.config import BUDGETS, PROFILES, ConfigError, RunConfig, config_keys, make_config
from roboaux_lab.names import AUX_LOSS_NAMES, UnknownNameError
from roboaux_lab.studies.errors import StudyError
from roboaux_lab.studies.spec import Arm, StudySpec, _display, is_sweep, is_sweep_file, resolve_file
from roboaux_lab.studies.store_names import StoreName
from roboaux_lab.studies.sweep_search import (
    DIRECTIONS,
    PRUNERS,
    SAMPLERS,
    Dist,
    Enqueued,
    Objective,
    Settings,
    parse_dist,
    parse_enqueue,
    parse_objective,
    parse_settings,
)
from roboaux_lab.studies.validate import (
    RESERVED,
    choice_field,
    name_field,
    overrides_field,
    parse_envs,
    parse_seeds,
    string_field,
)

FIELDS = ("name", "description", "envs", "seeds", "budget", "profile", "base", "search", "objective",
          "direction", "trials", "sampler", "pruner", "enqueue")  # fmt: skip
WEIGHTS = "aux.weights."
"""Search keys ``aux.weights.LOSS`` set one loss's weight in the ``aux.weights`` table."""
BASELINE_ARM = "no aux"


@dataclass(frozen=True, slots=True)
class SweepSpec:
    name: str
    source: str
    description: str
    envs: tuple[str, ...]
    seeds: tuple[int, ...]
    budget: str
    profile: str
    base: Mapping[str, Any]
    search: tuple[Dist, ...]
    objective: Objective
    direction: str
    trials: int
    sampler: Settings
    pruner: Settings
    enqueued: tuple[Enqueued, ...]
    declared_budget: str
    """The file's budget; ``--budget`` changes :attr:`budget` (and the store name) only."""

    @property
    def store_name(self) -> str:
        """The name of the sweep's study in the run store and in Optuna's storage (``NAME@BUDGET``
        under another budget, as studies)."""
        return str(StoreName(self.name, self.budget if self.budget != self.declared_budget else None))

    def study(self, arms: Sequence[Arm]) -> StudySpec:
        """A study of these arms on the sweep's envs, seeds, budget, profile and base: its store
        name is the sweep's, so every trial's jobs land in one store study."""
        return StudySpec(
            name=self.name,
            source=self.source,
            description=self.description,
            figures=(),
            envs=self.envs,
            seeds=self.seeds,
            budget=self.budget,
            profile=self.profile,
            base=self.base,
            arms=tuple(arms),
            declared_budget=self.declared_budget,
            declared_profile=self.profile,
        )

    def overrides(self, params: Mapping[str, Any]) -> dict[str, Any]:
        """A trial's arm overrides: its values, ``aux.weights.LOSS`` merged into the base's weights.

        A weight of 1 is left out of the table: the losses multiply by ``weights.get(loss, 1.0)``,
        so it is the same computation, and the untuned trial shares the base's jobs (one hash)."""
        out = {k: v for k, v in params.items() if not k.startswith(WEIGHTS)}
        weights = {k[len(WEIGHTS) :]: v for k, v in params.items() if k.startswith(WEIGHTS)}
        if weights:
            base = {AUX_LOSS_NAMES.canonical(k): v for k, v in dict(self.base.get("aux.weights", {})).items()}
            out["aux.weights"] = {k: v for k, v in (base | weights).items() if v != 1.0}
        return out

    def arm(self, label: str, params: Mapping[str, Any]) -> Arm:
        return Arm(label, self.overrides(params))

    @property
    def baseline(self) -> Arm:
        return Arm(BASELINE_ARM, dict(self.objective.baseline))

    @property
    def dists(self) -> dict[str, Dist]:
        return {d.key: d for d in self.search}

    def identity_json(self) -> str:
        """What a running sweep may not change (its trials would not compare): envs, seeds,
        budget, profile, base, search, objective and direction."""
        data = {
            "envs": list(self.envs),
            "seeds": list(self.seeds),
            "budget": self.budget,
            "profile": self.profile,
            "base": dict(self.base),
            "search": [d.to_dict() | {"key": d.key} for d in self.search],
            "objective": {
                "key": self.objective.key,
                "last": self.objective.last,
                "aggregate": self.objective.aggregate,
                "normalise": self.objective.normalise,
                "baseline": dict(self.objective.baseline),
            },
            "direction": self.direction,
        }
        return json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)


# --- finding and loading files ------------------------------------------------------------------


def sweep_files(studies_dir: Path) -> list[Path]:
    """The sweep files (with ``[search]``) in a folder, sorted by name."""
    return sorted(p for p in studies_dir.glob("*.toml") if is_sweep_file(p)) if studies_dir.is_dir() else []


def resolve_sweep(name_or_path: str | Path, studies_dir: Path) -> Path:
    return resolve_file(name_or_path, studies_dir, "sweep", sweep_files)


def load_sweep(name_or_path: str | Path, studies_dir: Path = Path("studies")) -> SweepSpec:
    """Read and validate a sweep file (see the module docstring).

    Raises:
        StudyError: The file is missing, is a study, or is invalid; one line naming file and field.
    """
    path = resolve_sweep(name_or_path, studies_dir)
    source = _display(path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise StudyError(f"{source}: invalid TOML: {e}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise StudyError(f"{source}: cannot read: {e}") from None
    if not is_sweep(data):
        raise StudyError(
            f"{source}: a study, not a sweep (no [search]): run it with `roboaux study run {path.stem}`"
        )
    return parse_sweep(data, source=source, stem=path.stem)


def parse_sweep(data: Mapping[str, Any], *, source: str, stem: str | None = None) -> SweepSpec:
    """Validate plain data (a parsed sweep file) into a :class:`SweepSpec`."""
    unknown = [k for k in data if k not in FIELDS]
    if unknown:
        hint = "; a sweep has [search] instead of arms" if unknown[0] == "arms" else ""
        raise StudyError(f"{source}: unknown field {unknown[0]!r}; valid: {', '.join(FIELDS)}{hint}")
    for key in ("envs", "seeds", "search"):
        if key not in data:
            raise StudyError(f"{source}: missing field {key!r}")
    budget = choice_field(data.get("budget", "full"), BUDGETS, f"{source}: budget", "budget")
    envs = parse_envs(data["envs"], f"{source}: envs")
    trials = data.get("trials", 20)
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise StudyError(f"{source}: trials: must be an integer >= 1, got {trials!r}")
    spec = SweepSpec(
        name=name_field(data.get("name", stem), source, stem),
        source=source,
        description=string_field(data.get("description", ""), f"{source}: description"),
        envs=envs,
        seeds=parse_seeds(data["seeds"], f"{source}: seeds"),
        budget=budget,
        profile=choice_field(data.get("profile", "thesis"), PROFILES, f"{source}: profile", "profile"),
        base=overrides_field(data.get("base", {}), f"{source}: base"),
        search=_search(data["search"], f"{source}: search"),
        objective=parse_objective(data.get("objective", {}), f"{source}: objective", len(envs)),
        direction=choice_field(
            data.get("direction", "maximize"), dict.fromkeys(DIRECTIONS), f"{source}: direction", "direction"
        ),
        trials=trials,
        sampler=parse_settings(data.get("sampler", "tpe"), f"{source}: sampler", SAMPLERS, "sampler"),
        pruner=parse_settings(data.get("pruner", "median"), f"{source}: pruner", PRUNERS, "pruner"),
        enqueued=(),
        declared_budget=budget,
    )
    defaults = check_search(spec, source)
    enqueued = parse_enqueue(data.get("enqueue", []), f"{source}: enqueue", spec.search, defaults)
    return replace(spec, enqueued=enqueued)


def with_budget(spec: SweepSpec, budget: str | None) -> SweepSpec:
    """The sweep under ``--budget`` (its own Optuna study and store study: ``NAME@BUDGET``)."""
    if budget is None:
        return spec
    out = replace(spec, budget=choice_field(budget, BUDGETS, "--budget", "budget"))
    check_search(out, f"{spec.source} with --budget {budget}")
    return out


def _search(value: Any, where: str) -> tuple[Dist, ...]:
    if not isinstance(value, Mapping) or not value:
        raise StudyError(f"{where}: must be a non-empty table of config key = distribution")
    keys, out = config_keys(), list[Dist]()
    for key, dist in _flat(value).items():
        at = f"{where}.{key}"
        if key in RESERVED:
            raise StudyError(f"{at}: {key!r} is set by the sweep's {RESERVED[key]!r} field, not searched")
        if key.startswith(WEIGHTS):
            try:
                key = WEIGHTS + AUX_LOSS_NAMES.canonical(key[len(WEIGHTS) :])
            except UnknownNameError as e:
                raise StudyError(f"{at}: {e}") from None
        elif key not in keys:
            valid = [k for k in keys if k not in RESERVED] + [f"{WEIGHTS}LOSS"]
            raise StudyError(f"{at}: unknown config key {key!r}; valid: {', '.join(valid)}")
        if key in [d.key for d in out]:
            raise StudyError(f"{at}: {key!r} is searched twice (an alias?)")
        out.append(parse_dist(key, dist, at))
    return tuple(out)


def _flat(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested tables (``[search.aux.lam]``) to dotted keys; a table with ``type`` is a distribution."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        nested = isinstance(v, Mapping) and "type" not in v and v
        if nested and all(isinstance(x, Mapping) for x in v.values()):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def check_search(spec: SweepSpec, source: str) -> dict[str, Any]:
    """Resolve the base, the baseline and each bound (or choice) of each key with the others at
    the base's values; returns those base values (the ``defaults`` an enqueued trial starts from)."""
    where = f"{source}: base"
    base = _resolve(spec, {}, where)
    defaults = {d.key: base_value(base, d.key) for d in spec.search}
    losses = set(base.aux.losses)
    for d in spec.search:
        loss = d.key[len(WEIGHTS) :] if d.key.startswith(WEIGHTS) else None
        if loss is not None and loss not in losses:
            raise StudyError(
                f"{source}: search.{d.key}: {loss!r} is not one of the base's aux.losses "
                f'({", ".join(sorted(losses)) or "none"}); add it to [base] "aux.losses"'
            )
        if loss is not None and "aux.losses" in spec.dists:
            raise StudyError(f"{source}: search.{d.key}: a loss weight cannot be searched with aux.losses")
        for value in d.corners():
            _resolve(spec, spec.overrides(defaults | {d.key: value}), f"{source}: search.{d.key} = {value!r}")
    _resolve(spec, dict(spec.objective.baseline), f"{source}: objective.baseline")
    return defaults


def _resolve(spec: SweepSpec, arm: Mapping[str, Any], where: str) -> RunConfig:
    overrides = {**spec.base, **arm, "env.id": spec.envs[0], "seed": spec.seeds[0]}
    try:
        return make_config(profile=spec.profile, budget=spec.budget, overrides=overrides)
    except ConfigError as e:
        raise StudyError(f"{where}: {e}") from None


def base_value(cfg: RunConfig, key: str) -> Any:
    """A dotted key's value in a config (``aux.weights.LOSS``: that weight, 1 when unset)."""
    if key.startswith(WEIGHTS):
        return float(cfg.aux.weights.get(key[len(WEIGHTS) :], 1.0))
    value: Any = cfg
    for part in key.split("."):
        value = getattr(value, part)
    return value
