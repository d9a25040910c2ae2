"""A study under another profile or base (``--profile``, ``--set``): its jobs, its store name, its
checks; and arms whose normaliser cannot act sharing the ``none`` job."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from study_helpers import REPO_STUDIES, THESIS_STUDIES, write_study

from roboaux_lab.config import PROFILES, make_config
from roboaux_lab.studies import (
    StoreName,
    StudyError,
    cells,
    expand,
    load_study,
    parse_store_name,
    run_flags,
    with_overrides,
)
from roboaux_lab.studies.store_names import set_text

# sha256 of "study|budget|env|arm|seed hash" lines (sorted) of every job of the four study files,
# full and smoke budgets, as they were before "initial, no aux" became the "none, no aux" job.
# Those two arms are left out; every other hash must stay (stored runs are found by them).
PINNED = "159e9dd26430adb21421657899dcd1152ed5a88eb0d75ad529abcfbdb17b3e49"


def _hash_lines() -> dict[str, str]:
    out = {}
    for name in THESIS_STUDIES:
        spec = load_study(name, REPO_STUDIES)
        for budget in ("full", "smoke"):
            for job in expand(with_overrides(spec, budget=budget)):
                for arm in job.arms:
                    out[f"{name}|{budget}|{job.env}|{arm}|{job.seed}"] = job.hash
    return out


def test_the_hashes_of_every_study_job_are_unchanged_but_the_shared_arm() -> None:
    lines = _hash_lines()
    kept = sorted(k for k in lines if "|initial, no aux|" not in k)
    assert len(kept) == 214
    digest = hashlib.sha256("\n".join(f"{k} {lines[k]}" for k in kept).encode()).hexdigest()
    assert digest == PINNED
    for budget in ("full", "smoke"):
        shared = f"normalisers|{budget}|Humanoid-v5|initial, no aux|0"
        assert lines[shared] == lines[shared.replace("initial", "none")]


def test_normalisers_initial_no_aux_is_the_none_job_and_fills_both_cells() -> None:
    spec = load_study("normalisers", REPO_STUDIES)
    jobs = expand(spec)
    assert len(jobs) == 7
    (shared,) = [j for j in jobs if j.also]
    assert shared.arms == ("none, no aux", "initial, no aux")
    assert shared.config.norm.name == "none" and shared.config.aux.losses == ()
    assert [j.position for j in jobs] == list(range(7))
    grid = cells(jobs, [a.label for a in spec.arms])
    assert [arm for _, arm in grid] == [a.label for a in spec.arms]  # every cell, in file order
    assert grid[("Humanoid-v5", "initial, no aux")] == grid[("Humanoid-v5", "none, no aux")] == [shared]


def test_only_a_normaliser_that_cannot_act_may_share_a_job(tmp_path: Path) -> None:
    no_aux = {"aux.losses": []}
    ok = write_study(
        tmp_path,
        "ok",
        arms={
            "none": {**no_aux, "norm.name": "none"},
            "initial": {**no_aux, "norm.name": "init_norm"},
            "continuous, raw main": {**no_aux, "norm.main_losses": False},
        },
    )
    (job,) = expand(load_study(ok))
    assert job.arms == ("none", "initial", "continuous, raw main")
    # the same normaliser asked twice (an alias) is still two arms giving one job: refused
    twice = write_study(
        tmp_path,
        "twice",
        arms={"a": {**no_aux, "norm.name": "initial"}, "b": {**no_aux, "norm.name": "init_norm"}},
    )
    with pytest.raises(StudyError, match=r"arms\[1\] \('b'\) gives the same jobs as arms\[0\] \('a'\)"):
        load_study(twice)


def test_a_profile_is_part_of_every_job_and_of_the_store_name() -> None:
    spec = load_study("individual-losses", REPO_STUDIES)
    code = with_overrides(spec, profile="code")
    assert (code.profile, code.declared_profile) == ("code", "thesis")
    assert code.store_name == "individual-losses+code"
    assert with_overrides(spec, profile="thesis").store_name == "individual-losses"  # the file's own
    assert with_overrides(code, budget="smoke").store_name == "individual-losses@smoke+code"
    assert with_overrides(spec, budget="smoke").store_name == "individual-losses@smoke"
    jobs = expand(with_overrides(spec, profile="code", budget="smoke"))
    assert len(jobs) == 72
    for job in jobs:
        c = job.config
        assert c.fidelity.profile == "code" and c.fidelity.legacy_actor_aux_bug and c.ddpg.tau == 0.01
        assert c.norm.eps == 1e-9  # the published runs
    thesis = {(j.env, j.arm, j.seed): j.hash for j in expand(with_overrides(spec, budget="smoke"))}
    assert not set(thesis.values()) & {j.hash for j in jobs}  # both profiles live side by side
    assert '"declared_profile":"thesis"' in code.to_json() and '"profile":"code"' in code.to_json()
    assert "declared_profile" not in spec.to_json()  # a study as written stores the spec as before


def test_profile_names_come_from_the_config_profiles(monkeypatch: pytest.MonkeyPatch) -> None:
    spec = load_study("joint-losses", REPO_STUDIES)
    with pytest.raises(StudyError, match=r"^--profile: unknown profile 'nope'; valid: thesis, code"):
        with_overrides(spec, profile="nope")
    monkeypatch.setitem(PROFILES, "extra", {"fidelity.profile": "extra", "ddpg.gamma": 0.9})
    out = with_overrides(spec, profile="extra")
    assert out.store_name == "joint-losses+extra"
    assert {j.config.ddpg.gamma for j in expand(out)} == {0.9}


def test_set_overrides_the_base_of_every_arm_and_names_the_store() -> None:
    spec = load_study("actor-critic", REPO_STUDIES)
    out = with_overrides(spec, profile="code", sets={"ddpg.tau": 0.005, "norm": {"eps": 1e-5}})
    assert out.sets == {"ddpg.tau": 0.005, "norm.eps": 1e-5}  # nested tables flatten, as in files
    assert out.store_name == "actor-critic+code[ddpg.tau=0.005,norm.eps=1e-05]"
    jobs = expand(out)
    assert {(j.config.ddpg.tau, j.config.norm.eps) for j in jobs} == {(0.005, 1e-5)}
    expected = make_config(
        profile="code", overrides={"ddpg.tau": 0.005, "norm.eps": 1e-5, "env.id": "Humanoid-v5"}
    )
    assert jobs[0].hash == expected.config_hash()  # the no-aux arm: base + set, nothing else


@pytest.mark.parametrize(
    ("sets", "message"),
    [
        (
            {"ddpg.taux": 1},
            r"^--set 'ddpg.taux': unknown config key; valid: env.kwargs, net.width, .*ddpg.tau,",
        ),
        ({"seed": 3}, r"^--set 'seed': set it with --seeds, not --set$"),
        ({"fidelity.profile": "code"}, r"^--set 'fidelity.profile': set it with --profile"),
        ({"aux.apply_to": "critic"}, r"^--set 'aux.apply_to': arms 'actor', 'critic', 'both' of .* set it"),
        ({"ddpg.tau": "fast"}, r"with --set ddpg.tau=fast: base: config key 'ddpg.tau' must be a finite"),
        ({"loop.warmup_cycles": 10_000}, r"with --set loop.warmup_cycles=10000: .*warmup_cycles"),
    ],
)
def test_bad_sets_are_one_line_naming_the_key(sets: dict[str, object], message: str) -> None:
    spec = load_study("actor-critic", REPO_STUDIES)
    with pytest.raises(StudyError, match=message) as info:
        with_overrides(spec, sets=sets)
    assert "\n" not in str(info.value)
    if "unknown config key" in message:
        assert "seed," not in str(info.value)  # the study's own fields are not offered


def test_store_names_parse_back_to_the_flags_that_made_them() -> None:
    sets = set_text({"aux.weights": {"tc": 2.0}, "ddpg.tau": 0.005, "fidelity.legacy_dup_l2": True})
    name = str(StoreName("individual-losses", "smoke", "code", sets))
    assert (
        name
        == 'individual-losses@smoke+code[aux.weights={"tc"=2.0},ddpg.tau=0.005,fidelity.legacy_dup_l2=true]'
    )
    assert parse_store_name(name) == StoreName("individual-losses", "smoke", "code", sets)
    assert run_flags(name) == (
        "--budget smoke --profile code --set 'aux.weights={\"tc\"=2.0}' --set ddpg.tau=0.005 "
        "--set fidelity.legacy_dup_l2=true"
    )
    assert parse_store_name("normalisers") == StoreName("normalisers")
    assert parse_store_name("x+code") == StoreName("x", None, "code")
    assert run_flags("individual-losses") == ""


def test_a_set_value_reads_back_as_the_same_value() -> None:
    from roboaux_lab.commands.train import parse_sets

    values = {
        "a.b": 1e-9,
        "c.d": ["tc", "caus"],
        "e.f": "true",
        "g.h": "thesis",
        "i.j": False,
        "k.l": {"g": 5.0},
    }
    assert parse_sets(list(set_text(values))) == values
