"""A study changed from the command line: ``--env``, ``--seeds``, ``--budget``, ``--profile``
and ``--set key=value`` (base overrides), each checked as the file's own fields are.

Every change but ``--env`` and ``--seeds`` gives the study another store name
(:mod:`roboaux_lab.studies.store_names`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

from roboaux_lab.config import BUDGETS, PROFILES, config_keys
from roboaux_lab.studies.errors import StudyError
from roboaux_lab.studies.spec import StudySpec, check_arms
from roboaux_lab.studies.store_names import MAX_LENGTH, set_text
from roboaux_lab.studies.validate import RESERVED, choice_field, flatten_overrides, parse_envs, parse_seeds


def with_overrides(
    spec: StudySpec,
    *,
    envs: Sequence[str] | None = None,
    seeds: Sequence[int] | None = None,
    budget: str | None = None,
    profile: str | None = None,
    sets: Mapping[str, Any] | None = None,
) -> StudySpec:
    """The study with envs, seeds, budget or profile replaced and base keys set (``--set``) from
    the command line, validated again.

    Raises:
        StudyError: An unknown env, budget, profile or config key, a bad seed list or value, a
            ``--set`` key that an arm sets itself, or an arm the new settings break.
    """
    added = check_sets(spec, sets or {})
    out = replace(
        spec,
        envs=parse_envs(list(envs), "--env") if envs is not None else spec.envs,
        seeds=parse_seeds(list(seeds), "--seeds") if seeds is not None else spec.seeds,
        budget=choice_field(budget, BUDGETS, "--budget", "budget") if budget is not None else spec.budget,
        profile=choice_field(profile, PROFILES, "--profile", "profile") if profile else spec.profile,
        declared_profile=spec.declared_profile or spec.profile,
        sets={**spec.sets, **added},
    )
    flags = [f"--budget {out.budget}"] if out.budget != spec.budget else []
    flags += [f"--profile {out.profile}"] if out.profile != spec.profile else []
    flags += [f"--set {item}" for item in set_text(added)]
    if flags:
        check_arms(out, f"{spec.source} with {' '.join(flags)}")
    if len(out.store_name) > MAX_LENGTH:
        raise StudyError(
            f"--set: the study's store name {out.store_name[:60]!r}... would pass {MAX_LENGTH} "
            "characters; put these overrides in a study file's [base] instead"
        )
    return out


def check_sets(spec: StudySpec, sets: Mapping[str, Any]) -> dict[str, Any]:
    """``--set`` keys, flattened and checked: known config keys that neither the study's own fields
    nor any arm set (an arm's override would silently win over the base). Values are checked with
    the arms (:func:`check_arms`)."""
    flat = flatten_overrides(sets)
    keys = config_keys()
    for key in flat:
        if key in RESERVED:
            flag = {"envs": "--env", "seeds": "--seeds"}.get(RESERVED[key], f"--{RESERVED[key]}")
            raise StudyError(f"--set {key!r}: set it with {flag}, not --set")
        if key not in keys:
            valid = [k for k in keys if k not in RESERVED]
            raise StudyError(f"--set {key!r}: unknown config key; valid: {', '.join(valid)}")
        arms = [a.label for a in spec.arms if key in a.overrides]
        if arms:
            raise StudyError(
                f"--set {key!r}: arm{'s' if len(arms) > 1 else ''} {', '.join(map(repr, arms))} of "
                f"{spec.source} set it {'themselves' if len(arms) > 1 else 'itself'}, and an arm's "
                "overrides win over the base that --set changes; write a study file instead"
            )
    return flat
