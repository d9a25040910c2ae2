"""Loading study files: every kind of bad file fails at load, naming the file, the field and the choices."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from study_helpers import REPO_STUDIES, study_text, write_study

from roboaux_lab.studies import StudyError, load_study, parse_seed_text, with_overrides

GOOD_FIELDS: dict[str, Any] = {"name": "x", "envs": ["Pendulum-v1"], "seeds": [0, 1], "budget": "smoke"}
GOOD_ARMS: list[dict[str, Any]] = [
    {"label": "no aux", "overrides": {"aux.losses": []}},
    {"label": "caus", "overrides": {"aux.losses": ["caus"]}},
]


def _write(
    tmp_path: Path,
    fields: dict[str, Any] | None = None,
    base: dict[str, Any] | None = None,
    arms: list[dict[str, Any]] | None = None,
    text: str | None = None,
) -> Path:
    path = tmp_path / "x.toml"
    path.write_text(
        text
        if text is not None
        else study_text({**GOOD_FIELDS, **(fields or {})}, base, GOOD_ARMS if arms is None else arms)
    )
    return path


def test_a_good_file_loads(tmp_path: Path) -> None:
    spec = load_study(_write(tmp_path, base={"net.width": 32}))
    assert (spec.name, spec.envs, spec.seeds, spec.budget, spec.profile) == (
        "x",
        ("Pendulum-v1",),
        (0, 1),
        "smoke",
        "thesis",
    )
    assert [a.label for a in spec.arms] == ["no aux", "caus"]
    assert spec.base == {"net.width": 32}
    assert spec.source.endswith("x.toml")


def _drop(d: dict[str, Any], key: str) -> dict[str, Any]:
    return {k: v for k, v in d.items() if k != key}


BAD_FILES: list[tuple[str, dict[str, Any], list[str]]] = [
    ("invalid toml", {"text": "name = 'x'\nenvs = [\n"}, ["x.toml: invalid TOML"]),
    (
        "unknown field",
        {"fields": {"seed": [0]}},
        ["unknown field 'seed'", "valid: name, description, figure"],
    ),
    (
        "missing envs",
        {"text": study_text(_drop(GOOD_FIELDS, "envs"), None, GOOD_ARMS)},
        ["missing field 'envs'"],
    ),
    ("missing arms", {"arms": []}, ["missing field 'arms'"]),
    ("empty arms", {"text": study_text(GOOD_FIELDS) + "arms = []\n"}, ["arms: must be a non-empty list"]),
    ("envs wrong type", {"fields": {"envs": "Pendulum-v1"}}, ["envs: must be a non-empty list of gymnasium"]),
    (
        "unknown env",
        {"fields": {"envs": ["Pendulum-v1", "HalfCheetha-v5"]}},
        ["envs[1]: unknown gymnasium env 'HalfCheetha-v5'", "did you mean", "HalfCheetah-v5"],
    ),
    (
        "env twice",
        {"fields": {"envs": ["Pendulum-v1", "Pendulum-v1"]}},
        ["envs[1]: 'Pendulum-v1' is listed twice"],
    ),
    ("seeds wrong type", {"fields": {"seeds": "0,1"}}, ["seeds: must be a non-empty list of integers >= 0"]),
    ("negative seed", {"fields": {"seeds": [0, -1]}}, ["seeds: must be a non-empty list of integers >= 0"]),
    ("seed twice", {"fields": {"seeds": [0, 1, 0]}}, ["seeds: seed 0 is listed twice"]),
    (
        "unknown budget",
        {"fields": {"budget": "fast"}},
        ["budget: unknown budget 'fast'", "valid: full, quick, smoke"],
    ),
    (
        "unknown profile",
        {"fields": {"profile": "paper"}},
        ["profile: unknown profile 'paper'", "valid: thesis, code"],
    ),
    ("name not the file's", {"fields": {"name": "y"}}, ["name: 'y' differs from the file name 'x.toml'"]),
    ("description wrong type", {"fields": {"description": 3}}, ["description: must be a string"]),
    ("figure wrong type", {"fields": {"figure": 5}}, ["figure: must be a string or a list of strings"]),
    (
        "unknown config key",
        {"arms": [GOOD_ARMS[0], {"label": "b", "overrides": {"aux.lossez": ["tc"]}}]},
        ["arms[1].overrides", "unknown config key 'aux.lossez'", "valid: aux.losses"],
    ),
    (
        "unknown loss",
        {"arms": [{"label": "a", "overrides": {"aux.losses": ["tcc"]}}]},
        ["arms[0].overrides", "unknown aux loss 'tcc'", "valid: caus, predict, prop, repeat, tc"],
    ),
    (
        "unknown normaliser",
        {"arms": [{"label": "a", "overrides": {"norm.name": "clipp"}}]},
        ["arms[0].overrides", "unknown normaliser 'clipp'", "valid: clip, continuous, initial, none"],
    ),
    (
        "bad value",
        {"arms": [{"label": "a", "overrides": {"aux.apply_to": "actr"}}]},
        ["arms[0].overrides", "'actr' is not one of actor, critic, both"],
    ),
    (
        "wrong value type",
        {"arms": [{"label": "a", "overrides": {"net.width": "wide"}}]},
        ["arms[0].overrides", "'net.width' must be an integer"],
    ),
    (
        "unknown base key",
        {"base": {"loop.epoch": 3}},
        ["base: unknown config key 'loop.epoch'", "loop.epochs"],
    ),
    (
        "reserved key",
        {"arms": [{"label": "a", "overrides": {"seed": 3}}]},
        ["arms[0].overrides: 'seed' is set by the study's 'seeds' field"],
    ),
    (
        "reserved nested key",
        {"base": {"env": {"id": "Ant-v5"}}},
        ["base: 'env.id' is set by the study's 'envs'"],
    ),
    (
        "duplicate label",
        {"arms": [GOOD_ARMS[0], {"label": "no aux", "overrides": {"aux.losses": ["tc"]}}]},
        ["arms[1].label: 'no aux' is already the label of arms[0]"],
    ),
    ("arm without label", {"arms": [{"overrides": {}}]}, ["arms[0]: missing field 'label'"]),
    (
        "unknown arm field",
        {"arms": [{"label": "a", "override": {}}]},
        ["arms[0]: unknown field 'override'", "valid: label, overrides"],
    ),
    ("arm not a table", {"text": study_text(GOOD_FIELDS) + "arms = [1]\n"}, ["arms[0]: must be a table"]),
    (
        "same jobs twice",
        {
            "arms": [
                {"label": "a", "overrides": {"aux.losses": ["tc"]}},
                {"label": "b", "overrides": {"aux.losses": ["temporal_coherence"]}},
            ]
        },
        ["arms[1] ('b') gives the same jobs as arms[0] ('a')"],
    ),
]


@pytest.mark.parametrize(("case", "change", "expected"), BAD_FILES, ids=[c[0] for c in BAD_FILES])
def test_a_bad_file_fails_at_load_naming_file_field_and_choices(
    tmp_path: Path, case: str, change: dict[str, Any], expected: list[str]
) -> None:
    path = _write(tmp_path, **change)
    with pytest.raises(StudyError) as info:
        load_study(path)
    message = str(info.value)
    assert message.startswith(str(path)) or message.startswith("x.toml") or str(path) in message
    for part in expected:
        assert part in message, message
    assert "\n" not in message


def test_nested_override_tables_mean_the_same_as_dotted_keys(tmp_path: Path) -> None:
    dotted = load_study(
        _write(tmp_path, arms=[{"label": "a", "overrides": {"aux.losses": ["tc"], "aux.lam": 5.0}}])
    )
    text = (
        study_text(GOOD_FIELDS)
        + '\n[[arms]]\nlabel = "a"\n[arms.overrides.aux]\nlosses = ["tc"]\nlam = 5.0\n'
    )
    nested = load_study(_write(tmp_path, text=text))
    assert nested.arms[0].overrides == dotted.arms[0].overrides == {"aux.losses": ["tc"], "aux.lam": 5.0}


def test_names_and_paths_resolve_and_unknown_names_list_the_studies(tmp_path: Path) -> None:
    write_study(tmp_path, "mine", arms={"a": {}})
    assert load_study("mine", tmp_path).name == "mine"
    assert load_study(tmp_path / "mine.toml").name == "mine"
    with pytest.raises(StudyError, match=r"unknown study 'nope'; valid: .*individual-losses"):
        load_study("nope", REPO_STUDIES)
    with pytest.raises(StudyError, match="no study file"):
        load_study(tmp_path / "nope.toml")


def test_command_line_overrides_are_validated_too(tmp_path: Path) -> None:
    spec = load_study(_write(tmp_path))
    out = with_overrides(spec, envs=["MountainCarContinuous-v0"], seeds=[3, 4], budget="quick")
    assert (out.envs, out.seeds, out.budget, out.declared_budget) == (
        ("MountainCarContinuous-v0",),
        (3, 4),
        "quick",
        "smoke",
    )
    with pytest.raises(
        StudyError, match=r"^--env: unknown gymnasium env .Pendulum-v9.; did you mean: .*Pendulum-v1"
    ):
        with_overrides(spec, envs=["Pendulum-v9"])
    with pytest.raises(StudyError, match=r"^--budget: unknown budget 'huge'; valid: full, quick, smoke"):
        with_overrides(spec, budget="huge")
    with pytest.raises(StudyError, match="--seeds: seed 1 is listed twice"):
        with_overrides(spec, seeds=[1, 1])


def test_a_budget_that_breaks_an_arm_is_caught(tmp_path: Path) -> None:
    # 3 warm-up cycles need more than one 1-cycle epoch: fine at quick (50 epochs), not at smoke (3)
    path = _write(tmp_path, fields={"budget": "quick"}, base={"loop.cycles": 1, "loop.warmup_cycles": 3})
    spec = load_study(path)
    with pytest.raises(StudyError, match=r"with --budget smoke: base: .*warmup_cycles"):
        with_overrides(spec, budget="smoke")


@pytest.mark.parametrize(
    ("text", "seeds"), [("0,1,2", [0, 1, 2]), ("0-4", [0, 1, 2, 3, 4]), ("0-1, 7", [0, 1, 7]), ("5", [5])]
)
def test_seed_text(text: str, seeds: list[int]) -> None:
    assert parse_seed_text(text) == seeds


@pytest.mark.parametrize("text", ["", "a", "3-1", "1-", "-1", "1.5"])
def test_bad_seed_text(text: str) -> None:
    with pytest.raises(StudyError, match="--seeds: expected integers"):
        parse_seed_text(text)
