"""Sweep files: a good one loads with every setting explicit; every kind of bad one fails at load
in one line that names the file, the field and the valid choices."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest
from study_helpers import REPO_STUDIES
from sweep_helpers import good_sweep, write_sweep

from roboaux_lab.studies import StudyError, load_study, study_files
from roboaux_lab.studies.sweep import load_sweep, sweep_files, with_budget

FLOAT = {"type": "float", "low": 0.1, "high": 10.0}
INT = {"type": "int", "low": 16, "high": 64}


def _search(**entries: Any) -> dict[str, Any]:
    search = copy.deepcopy(good_sweep()["search"])
    search.update(entries)
    return {k: v for k, v in search.items() if v is not None}


def test_a_good_sweep_loads_with_every_setting_explicit(tmp_path: Path) -> None:
    spec = load_sweep(write_sweep(tmp_path, good_sweep()))
    assert (spec.name, spec.envs, spec.seeds, spec.budget, spec.trials) == (
        "x",
        ("Pendulum-v1",),
        (0, 1),
        "smoke",
        4,
    )
    assert [d.key for d in spec.search] == ["aux.weights.caus", "aux.lam", "net.width", "norm.name"]
    assert spec.dists["net.width"].step == 16 and spec.dists["aux.lam"].log
    assert spec.sampler.name == "tpe" and spec.sampler.settings == {
        "seed": 0, "multivariate": True, "constant_liar": True, "n_startup_trials": 10, "n_ei_candidates": 24,
    }  # fmt: skip
    assert spec.pruner.name == "median" and spec.pruner.settings["n_warmup_steps"] == 0
    # one env: raw returns; the no-aux baseline drops the losses and their weights
    assert not spec.objective.normalise and spec.objective.aggregate == "mean" and spec.objective.last == 1
    assert spec.baseline.overrides == {"aux.losses": [], "aux.weights": {}}
    # the enqueued trial takes every search key's base value (weights default to 1)
    (defaults,) = spec.enqueued
    assert defaults.params == {
        "aux.weights.caus": 1.0,
        "aux.lam": 10.0,
        "net.width": 64,
        "norm.name": "continuous",
    }


def test_trial_overrides_merge_weights_into_the_base_table_leaving_out_weights_of_one(tmp_path: Path) -> None:
    data = good_sweep(base={"aux.losses": ["caus", "tc"], "aux.weights": {"temporal_coherence": 0.5}})
    spec = load_sweep(write_sweep(tmp_path, data))
    params = dict(spec.enqueued[0].params)
    assert spec.overrides(params)["aux.weights"] == {"tc": 0.5}  # caus at 1: the same computation
    assert spec.overrides(params | {"aux.weights.caus": 3.0})["aux.weights"] == {"tc": 0.5, "caus": 3.0}
    assert spec.overrides(params)["aux.lam"] == 10.0 and "aux.weights.caus" not in spec.overrides(params)


def test_the_trial_study_shares_the_sweeps_store_name_and_budget_changes_it(tmp_path: Path) -> None:
    spec = load_sweep(write_sweep(tmp_path, good_sweep(budget="quick")))
    study = spec.study([spec.baseline])
    assert study.store_name == spec.store_name == "x"
    smoke = with_budget(spec, "smoke")
    assert smoke.store_name == smoke.study([smoke.baseline]).store_name == "x@smoke"
    assert smoke.identity_json() != spec.identity_json()
    with pytest.raises(StudyError, match="--budget: unknown budget 'tiny'; valid: full, quick, smoke"):
        with_budget(spec, "tiny")


def test_normalising_is_the_default_with_several_envs(tmp_path: Path) -> None:
    spec = load_sweep(write_sweep(tmp_path, good_sweep(envs=["Pendulum-v1", "MountainCarContinuous-v0"])))
    assert spec.objective.normalise


def test_the_shipped_sweep_loads() -> None:
    spec = load_sweep("tune-aux-weights", REPO_STUDIES)
    assert spec.envs == ("HalfCheetah-v5", "Humanoid-v5") and spec.seeds == (0, 1, 2)
    assert {d.key for d in spec.search} == {
        "aux.weights.caus", "aux.weights.repeat", "aux.weights.tc", "aux.lam", "norm.aux_ratio",
    }  # fmt: skip
    assert spec.objective.normalise and spec.budget == "quick" and spec.trials >= 20
    assert [e.label for e in spec.enqueued] == ["defaults"]
    one_env = load_sweep("tune-aux-weights-halfcheetah", REPO_STUDIES)  # issue 14's quick sweep
    assert one_env.envs == ("HalfCheetah-v5",) and one_env.search == spec.search
    assert one_env.budget == "quick" and one_env.trials >= 20


def test_studies_and_sweeps_keep_to_their_own_commands(tmp_path: Path) -> None:
    assert "tune-aux-weights" not in [p.stem for p in study_files(REPO_STUDIES)]
    assert [p.stem for p in sweep_files(REPO_STUDIES)] == ["tune-aux-weights-halfcheetah", "tune-aux-weights"]
    with pytest.raises(
        StudyError, match=r"a sweep \(\[search\]\), not a study: run it with `roboaux tune run"
    ):
        load_study("tune-aux-weights", REPO_STUDIES)
    with pytest.raises(StudyError, match=r"a study, not a sweep .*`roboaux study run individual-losses`"):
        load_sweep("individual-losses", REPO_STUDIES)
    with pytest.raises(
        StudyError, match="unknown sweep 'nope'; valid: tune-aux-weights-halfcheetah, tune-aux-weights"
    ):
        load_sweep("nope", REPO_STUDIES)


W = "x.toml: "
S = _search
BAD: list[tuple[str, dict[str, Any], str]] = [
    ("arms in a sweep", {"arms": []},
     W + "unknown field 'arms'; valid: name, .*a sweep has \\[search\\] instead"),
    ("no search", {"search": None}, W + "a study, not a sweep \\(no \\[search\\]\\)"),
    ("empty search", {"search": {}}, W + "search: must be a non-empty table"),
    ("unknown key", {"search": S(**{"aux.lamb": FLOAT})},
     W + "search.aux.lamb: unknown config key 'aux.lamb'; valid: .*aux.lam, .*aux.weights.LOSS"),
    ("reserved key", {"search": S(seed={"type": "int", "low": 0, "high": 3})},
     W + "search.seed: 'seed' is set by the sweep's 'seeds' field"),
    ("unknown loss weight", {"search": S(**{"aux.weights.cause": FLOAT})},
     W + "search.aux.weights.cause: unknown aux loss 'cause'"),
    ("weight of a loss not in the base", {"search": S(**{"aux.weights.repeat": FLOAT})},
     W + "search.aux.weights.repeat: 'repeat' is not one of the base's aux.losses \\(caus, tc\\)"),
    ("a key twice by alias", {"search": S(**{"aux.weights.causality": FLOAT})},
     W + "search.aux.weights.causality: 'aux.weights.caus' is searched twice"),
    ("not a table", {"search": S(**{"aux.lam": 3.0})}, W + "search.aux.lam: must be a table such as"),
    ("unknown type", {"search": S(**{"aux.lam": {"type": "uniform", "low": 1, "high": 2}})},
     W + "search.aux.lam.type: unknown distribution 'uniform'; valid: float, int, categorical"),
    ("a field of another type", {"search": S(**{"aux.lam": FLOAT | {"step": 1}})},
     W + "search.aux.lam: unknown field 'step'; valid for float: type, low, high, log"),
    ("low >= high", {"search": S(**{"aux.lam": {"type": "float", "low": 5.0, "high": 5.0}})},
     W + "search.aux.lam: low 5.0 must be below high 5.0"),
    ("log with low <= 0", {"search": S(**{"aux.lam": FLOAT | {"low": 0.0, "log": True}})},
     W + "search.aux.lam: log needs low > 0, got low 0.0"),
    ("missing bound", {"search": S(**{"aux.lam": {"type": "float", "low": 1.0}})},
     W + "search.aux.lam: missing field 'high'"),
    ("int with a float bound", {"search": S(**{"net.width": {"type": "int", "low": 16.0, "high": 64}})},
     W + "search.net.width.low: must be an integer, got 16.0"),
    ("int step off the range", {"search": S(**{"net.width": INT | {"step": 20}})},
     W + "search.net.width: high - low \\(48\\) must be a multiple of step 20"),
    ("int step with log", {"search": S(**{"net.width": INT | {"step": 16, "log": True}})},
     W + "search.net.width: step and log cannot be combined"),
    ("no choices", {"search": S(**{"norm.name": {"type": "categorical", "choices": []}})},
     W + "search.norm.name.choices: must be a non-empty list"),
    ("a choice twice", {"search": S(**{"norm.name": {"type": "categorical", "choices": ["clip", "clip"]}})},
     W + "search.norm.name.choices: a choice is listed twice"),
    ("a list as a choice", {"search": S(**{"aux.losses": {"type": "categorical", "choices": [["tc"]]}})},
     W + "search.aux.losses.choices: must be strings, numbers or booleans"),
    ("a bound the config refuses", {"search": S(**{"net.width": {"type": "int", "low": 0, "high": 64}})},
     W + "search.net.width = 0: config key 'net.width' must be positive, got 0"),
    ("a float for an int key", {"search": S(**{"net.depth": FLOAT})},
     W + "search.net.depth = 0.1: config key 'net.depth' must be an integer, got 0.1"),
    ("a choice the config refuses", {"search": S(**{"norm.name": {"type": "categorical",
                                                                        "choices": ["clip", "nope"]}})},
     W + "search.norm.name = 'nope': unknown normaliser 'nope'"),
    ("objective field", {"objective": {"metric": "x"}},
     W + "objective: unknown field 'metric'; valid: key, last, aggregate, normalise, baseline"),
    ("objective aggregate", {"objective": {"aggregate": "median"}},
     W + "objective.aggregate: unknown aggregate 'median'; valid: mean, iqm"),
    ("objective last", {"objective": {"last": 0}}, W + "objective.last: must be an integer >= 1, got 0"),
    ("objective normalise", {"objective": {"normalise": "yes"}},
     W + "objective.normalise: must be true or false"),
    ("baseline key", {"objective": {"baseline": {"aux.losez": []}}},
     W + "objective.baseline: unknown config key 'aux.losez'"),
    ("baseline keeping weights", {"base": {"aux.losses": ["caus"], "aux.weights": {"caus": 2.0}},
                                  "search": S(**{"aux.weights.caus": None}),
                                  "objective": {"baseline": {"aux.losses": []}}},
     W + "objective.baseline: config key 'aux.weights' names losses not in aux.losses"),
    ("direction", {"direction": "up"}, W + "direction: unknown direction 'up'; valid: maximize, minimize"),
    ("trials", {"trials": 0}, W + "trials: must be an integer >= 1, got 0"),
    ("sampler", {"sampler": {"name": "cmaes"}},
     W + "sampler.name: unknown sampler 'cmaes'; valid: tpe, random"),
    ("sampler setting", {"sampler": {"name": "tpe", "seeed": 1}},
     W + "sampler: unknown setting 'seeed' of the tpe sampler; valid: seed, multivariate, constant_liar"),
    ("random has no tpe settings", {"sampler": {"name": "random", "multivariate": True}},
     W + "sampler: unknown setting 'multivariate' of the random sampler; valid: seed"),
    ("sampler bool", {"sampler": {"name": "tpe", "multivariate": 1}},
     W + "sampler.multivariate: must be true or false, got 1"),
    ("sampler int", {"sampler": {"name": "tpe", "n_startup_trials": -1}},
     W + "sampler.n_startup_trials: must be an integer >= 0, got -1"),
    ("pruner", {"pruner": "percentile"},
     W + "pruner.name: unknown pruner 'percentile'; valid: median, hyperband, none"),
    ("pruner setting", {"pruner": {"name": "median", "reduction_factor": 3}},
     W + "pruner: unknown setting 'reduction_factor' of the median pruner; valid: n_startup_trials"),
    ("none takes no settings", {"pruner": {"name": "none", "n_warmup_steps": 3}},
     W + "pruner: unknown setting 'n_warmup_steps' of the none pruner; valid: none"),
    ("hyperband resources", {"pruner": {"name": "hyperband", "min_resource": 5, "max_resource": 5}},
     W + "pruner.max_resource: must be above min_resource 5"),
    ("hyperband reduction", {"pruner": {"name": "hyperband", "reduction_factor": 1}},
     W + "pruner.reduction_factor: must be an integer >= 2, got 1"),
    ("enqueue label", {"enqueue": [{"params": {}}]}, W + "enqueue\\[0\\].label: missing or empty"),
    ("enqueue label twice", {"enqueue": [{"label": "a"}, {"label": "a"}]},
     W + "enqueue\\[1\\].label: 'a' is already the label of another"),
    ("enqueue field", {"enqueue": [{"label": "a", "overrides": {}}]},
     W + "enqueue\\[0\\]: unknown field 'overrides'; valid: label, params"),
    ("enqueue key", {"enqueue": [{"label": "a", "params": {"aux.lamb": 3.0}}]},
     W + "enqueue\\[0\\].params: 'aux.lamb' is not a search key; valid: aux.weights.caus, aux.lam"),
    ("enqueue value", {"enqueue": [{"label": "a", "params": {"aux.lam": 500.0}}]},
     W + "enqueue\\[0\\].params: 'aux.lam' = 500.0 is outside float in \\[1, 100\\] \\(log\\)"),
    ("enqueue base value outside", {"search": S(**{"aux.lam": {"type": "float", "low": 20.0, "high": 90.0}})},
     W + "enqueue\\[0\\].params: 'aux.lam' = 10.0 \\(the base's value; give 'aux.lam' in params\\)"),
    ("enqueue int off the step", {"enqueue": [{"label": "a", "params": {"net.width": 40}}]},
     W + "enqueue\\[0\\].params: 'net.width' = 40 is outside int in \\[16, 64\\] step 16"),
    ("enqueue choice", {"enqueue": [{"label": "a", "params": {"norm.name": "none"}}]},
     W + "enqueue\\[0\\].params: 'norm.name' = 'none' is outside one of 'clip', 'continuous'"),
]  # fmt: skip


@pytest.mark.parametrize(("what", "changes", "message"), BAD, ids=[b[0] for b in BAD])
def test_a_bad_sweep_fails_at_load_in_one_line(
    tmp_path: Path, what: str, changes: dict[str, Any], message: str
) -> None:
    path = write_sweep(tmp_path, good_sweep(**changes))
    with pytest.raises(StudyError, match=message) as info:
        load_sweep(path)
    assert "\n" not in str(info.value)


def test_nested_search_tables_mean_dotted_keys(tmp_path: Path) -> None:
    path = tmp_path / "x.toml"
    path.write_text(
        'envs = ["Pendulum-v1"]\nseeds = [0]\n[search.aux.lam]\ntype = "float"\nlow = 1.0\nhigh = 20.0\n'
        '[search.ddpg]\ntau = { type = "float", low = 0.001, high = 0.01, log = true }\n'
    )
    spec = load_sweep(path)
    assert [d.key for d in spec.search] == ["aux.lam", "ddpg.tau"] and spec.trials == 20
