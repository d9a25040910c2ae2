"""The thesis' study files and their expansion: counts, order, stability, and what overlaps."""

from __future__ import annotations

import itertools

import pytest
from study_helpers import REPO_STUDIES, THESIS_STUDIES

from roboaux_lab.agent.envs import THESIS_ENVS
from roboaux_lab.studies import JobSpec, cells, estimate, expand, load_study, study_files, with_overrides
from roboaux_lab.studies.packs import plan_packs

COUNTS = {"actor-critic": 4, "individual-losses": 72, "joint-losses": 24, "normalisers": 7}
FIGURES = {
    "actor-critic": ("figure4",),
    "individual-losses": ("figure5",),
    "joint-losses": ("figure6", "figure7"),
    "normalisers": ("figure8",),
}


def _jobs(name: str) -> list[JobSpec]:
    return expand(load_study(name, REPO_STUDIES))


SWEEP_RESULTS = ("tune-aux-weights-halfcheetah-best",)
"""Studies written by `roboaux tune best` from a committed sweep (the checked best configuration)."""


def test_the_studies_folder_holds_the_thesis_studies_and_the_sweeps_results() -> None:
    # sweeps (files with [search]) live beside them; study_files leaves them out
    assert sorted(p.stem for p in study_files(REPO_STUDIES)) == sorted(THESIS_STUDIES + SWEEP_RESULTS)
    for name in SWEEP_RESULTS:  # each says where it came from, and is no thesis figure
        text = (REPO_STUDIES / f"{name}.toml").read_text()
        assert text.startswith("# Written by `roboaux tune best ")
        assert not load_study(name, REPO_STUDIES).figures


@pytest.mark.parametrize("name", THESIS_STUDIES)
def test_thesis_studies_load_with_the_thesis_budget_and_their_figure(name: str) -> None:
    spec = load_study(name, REPO_STUDIES)
    assert spec.budget == spec.declared_budget == "full" and spec.profile == "thesis"
    assert spec.figures == FIGURES[name]
    assert spec.store_name == name
    jobs = expand(spec)
    assert len(jobs) == COUNTS[name]
    # every cell has a job; normalisers' "initial, no aux" runs "none, no aux"'s (one computation)
    assert sum(len(j.arms) for j in jobs) == len(spec.envs) * len(spec.arms) * len(spec.seeds)
    assert len({j.hash for j in jobs}) == len(jobs)
    assert all(j.config.loop.epochs == 500 and j.config.budget == "full" for j in jobs)
    if any(not a.overrides.get("aux.losses") for a in spec.arms) and name != "normalisers":
        assert "no aux" in [a.label for a in spec.arms]


def test_individual_losses_is_four_envs_by_six_arms_by_three_seeds_env_major() -> None:
    jobs = _jobs("individual-losses")
    arms = ["no aux", "tc", "prop", "caus", "repeat", "predict"]
    expected = list(itertools.product(THESIS_ENVS, arms, [0, 1, 2]))
    assert [(j.env, j.arm, j.seed) for j in jobs] == expected
    assert [j.position for j in jobs] == list(range(72))
    by_arm = {j.arm: j.config.aux.losses for j in jobs if j.env == "Ant-v5"}
    assert by_arm == {
        "no aux": (),
        "tc": ("tc",),
        "prop": ("prop",),
        "caus": ("caus",),
        "repeat": ("repeat",),
        "predict": ("predict",),
    }
    assert all(j.config.env.id == j.env and j.config.seed == j.seed for j in jobs)
    # every job of an env shares one pack key (the arms differ only in aux-step fields); envs do not
    keys = {j.env: j.pack_key for j in jobs}
    assert len(set(keys.values())) == 4
    assert all(j.pack_key == keys[j.env] for j in jobs)
    assert list(cells(jobs)) == list(itertools.product(THESIS_ENVS, arms))


def test_actor_critic_and_normalisers_set_what_their_figures_vary() -> None:
    ac = {j.arm: (j.config.aux.losses, j.config.aux.apply_to) for j in _jobs("actor-critic")}
    assert ac == {
        "no aux": ((), "both"),
        "actor": (("caus",), "actor"),
        "critic": (("caus",), "critic"),
        "both": (("caus",), "both"),
    }
    norms = {j.arm: (j.config.norm.name, j.config.aux.losses) for j in _jobs("normalisers")}
    assert sorted(set(n for n, _ in norms.values())) == ["clip", "continuous", "initial", "none"]
    assert sum(1 for _, losses in norms.values() if losses == ("caus",)) == 4
    assert {j.env for j in _jobs("normalisers")} == {"Humanoid-v5"}
    joint = {j.arm: j.config.aux.losses for j in _jobs("joint-losses")}
    assert joint == {"no aux": (), "all": ("caus", "prop", "repeat", "tc")}


def test_expansion_is_stable_across_loads() -> None:
    a, b = _jobs("joint-losses"), _jobs("joint-losses")
    assert [(j.position, j.hash) for j in a] == [(j.position, j.hash) for j in b]


def test_overlapping_thesis_studies_share_their_common_jobs() -> None:
    ind, joint = {j.hash: j for j in _jobs("individual-losses")}, {j.hash: j for j in _jobs("joint-losses")}
    shared = set(ind) & set(joint)
    assert len(shared) == 12 and {ind[h].arm for h in shared} == {"no aux"}
    ac = {j.hash: j for j in _jobs("actor-critic")}
    # Humanoid seed 0: the no-aux baseline and causality on both networks
    assert sorted(ac[h].arm for h in set(ac) & set(ind)) == ["both", "no aux"]
    norms = {j.hash: j for j in _jobs("normalisers")}
    assert sorted(norms[h].arm for h in set(norms) & set(ind)) == ["continuous, caus", "continuous, no aux"]


def test_command_line_overrides_change_the_grid_and_the_store_name() -> None:
    spec = load_study("individual-losses", REPO_STUDIES)
    smoke = with_overrides(spec, envs=["HalfCheetah-v5"], seeds=[0], budget="smoke")
    jobs = expand(smoke)
    assert len(jobs) == 6 and [j.arm for j in jobs][:2] == ["no aux", "tc"]
    assert all(j.config.loop.epochs == 3 and j.config.budget == "smoke" for j in jobs)
    assert smoke.store_name == "individual-losses@smoke"
    assert with_overrides(spec, seeds=[0, 1, 2, 3, 4]).store_name == "individual-losses"
    assert len(expand(with_overrides(spec, seeds=[0, 1, 2, 3, 4]))) == 120


def test_the_cost_estimate_counts_env_steps() -> None:
    jobs = _jobs("individual-losses")
    packs = plan_packs(jobs, {j.pack_key: 3 for j in jobs})
    cost = estimate(packs, workers=2)
    assert cost.env_steps == 72 * 500 * 20 * 100 and cost.jobs == 72
    assert 3600 < cost.seconds < 7 * 24 * 3600
    assert estimate(packs, workers=4).seconds < cost.seconds
