"""report claims: the claims data against the study files and the review, verdicts on known stores.

Each store holds final returns chosen so that the answer is known: an arm that clearly helps, one
that clearly hurts a "helps" claim, overlapping noise, a study that is missing, one seed only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from claims_helpers import build_known, rest, store_study
from report_helpers import cfg

from roboaux_lab.db import RunStore, init_db
from roboaux_lab.reports import claims, claims_report, claims_store, roles
from roboaux_lab.reports import stats as st
from roboaux_lab.reports.claims_data import CLAIMS, DIRECTIONS
from roboaux_lab.reports.loading import NothingToDraw
from roboaux_lab.studies import load_study

STUDIES = Path(__file__).resolve().parents[2] / "studies"


@pytest.fixture(scope="module")
def known(tmp_path_factory: pytest.TempPathFactory) -> str:
    return build_known(init_db(f"sqlite:///{tmp_path_factory.mktemp('claims') / 'store.sqlite'}"))


def row(table, claim_id: str) -> dict[str, object]:
    return table[table["id"] == claim_id].iloc[0].to_dict()


# --- the claims data ---------------------------------------------------------------------------


def test_every_claim_names_an_arm_and_env_of_its_study_file() -> None:
    specs = {c.study: load_study(c.study, STUDIES) for c in CLAIMS}
    for c in CLAIMS:
        spec = specs[c.study]
        assert c.figure in spec.figures, c.id
        labels = [a.label for a in spec.arms]
        for arm in (c.arm, c.baseline):
            assert arm is None or arm in labels, (c.id, arm, labels)
        assert c.env is None or c.env in spec.envs, c.id
        assert c.direction in DIRECTIONS and c.quote and c.where.startswith("§"), c.id
        assert c.scored == (c.arm is not None and c.baseline is not None and c.env is not None), c.id
    assert len({c.id for c in CLAIMS}) == len(CLAIMS)
    for spec in specs.values():  # hints leave out --profile / --budget for these
        assert (spec.profile, spec.budget) == (claims_store.DEFAULT_PROFILE, claims_store.FILE_BUDGET)
        role = claims_store.ROLES[spec.name]  # a run's label from its config: the file's label
        for arm in spec.arms:
            assert role(pd.Series({"arm": "?", **spec.base, **arm.overrides}, dtype=object)) == arm.label


REVIEW = [  # /work/shared/spec/review-2026-12.md, "The thesis' claims", figures 4-8
    ("figure4", "Humanoid", "actor", "no aux", "helps"),
    ("figure4", "Humanoid", "critic", "no aux", "helps"),
    ("figure4", "Humanoid", "both", "actor", "better-than"),
    ("figure4", "Humanoid", "both", "critic", "better-than"),
    ("figure5", "HalfCheetah", "tc", "no aux", "helps"),
    ("figure5", "HumanoidStandup", "tc", "no aux", "helps"),
    ("figure5", "Ant", "prop", "no aux", "helps"),
    ("figure5", "HalfCheetah", "prop", "no aux", "hurts"),
    ("figure5", "Humanoid", "prop", "no aux", "hurts"),
    ("figure5", "HalfCheetah", "caus", "no aux", "helps"),
    ("figure5", "Humanoid", "caus", "no aux", "helps"),
    ("figure5", "HumanoidStandup", "caus", "no aux", "helps"),
    ("figure5", "Ant", "caus", "no aux", "hurts"),
    ("figure5", "Humanoid", "repeat", "no aux", "helps"),
    ("figure5", "HalfCheetah", "repeat", "no aux", "hurts"),
    *[
        ("figure5", e, "predict", "no aux", "no effect")
        for e in ("Ant", "HalfCheetah", "Humanoid", "HumanoidStandup")
    ],
    *[
        ("figure6", e, "all", "no aux", "no gain")
        for e in ("Ant", "HalfCheetah", "Humanoid", "HumanoidStandup")
    ],
    *[
        ("figure8", "Humanoid", f"{n}, caus", f"{n}, no aux", "no effect")
        for n in ("none", "clip", "initial")
    ],
    ("figure8", "Humanoid", "continuous, caus", "continuous, no aux", "changes"),
]
REVIEW_DESCRIPTIVE = [  # the review's claims that are not about the final return
    "fig5/no-loss-everywhere",
    "fig5/every-env-has-one",
    "fig5/gains-late",
    "fig7/seed-decides",
    "fig8/clip-gradients",
    "fig8/initial-gradients",
]


def test_every_claim_of_the_review_is_present() -> None:
    have = {
        (c.figure, roles.env_base(c.env), c.arm, c.baseline, c.direction)
        for c in CLAIMS
        if c.scored and c.env
    }
    for claim in REVIEW:
        assert claim in have, claim
    by_id = {c.id: c for c in CLAIMS}
    for cid in REVIEW_DESCRIPTIVE:
        assert cid in by_id and not by_id[cid].scored and by_id[cid].note, cid


# --- the rule and the difference CI --------------------------------------------------------------


@pytest.mark.parametrize(
    ("direction", "lo", "hi", "expected"),
    [
        ("helps", 1.0, 5.0, "supported"),
        ("helps", -5.0, -1.0, "contradicted"),
        ("helps", -1.0, 5.0, "inconclusive"),
        ("better-than", 0.5, 2.0, "supported"),
        ("hurts", -5.0, -1.0, "supported"),
        ("hurts", 1.0, 5.0, "contradicted"),
        ("no effect", -9.0, 9.0, "supported"),
        ("no effect", 11.0, 30.0, "contradicted"),
        ("no effect", 5.0, 30.0, "inconclusive"),  # a real effect of unknown size is not "no effect"
        ("no effect", -30.0, 30.0, "inconclusive"),  # straddling 0 is not evidence of no effect
        ("no gain", -50.0, 10.0, "supported"),
        ("no gain", 11.0, 50.0, "contradicted"),
        ("no gain", 5.0, 50.0, "inconclusive"),
        ("changes", 11.0, 50.0, "supported"),
        ("changes", -9.0, 9.0, "contradicted"),
        ("changes", -30.0, 30.0, "inconclusive"),
    ],
)
def test_verdict_rule(direction: str, lo: float, hi: float, expected: str) -> None:
    assert claims.verdict(direction, lo, hi, margin=10.0)[0] == expected


def test_difference_ci_by_hand() -> None:
    rng = np.random.default_rng(0)
    assert st.difference_bootstrap_ci([5.0, 5.0, 5.0], [2.0, 2.0], rng=rng, reps=200) == (3.0, 3.0, 3.0)
    # two tasks: the per-task differences (3 and -1) averaged
    assert st.difference_bootstrap_ci([[5.0], [1.0]], [[2.0], [2.0]], rng=rng, reps=200) == (1.0, 1.0, 1.0)
    a = st.difference_bootstrap_ci([1.0, 2.0, 9.0], [0.0, 4.0], rng=np.random.default_rng(3), reps=500)
    b = st.difference_bootstrap_ci([1.0, 2.0, 9.0], [0.0, 4.0], rng=np.random.default_rng(3), reps=500)
    assert a == b and a[0] == pytest.approx(4.0 - 2.0) and a[1] < a[0] < a[2]
    # the interval's ends are reachable differences: min(x) - max(y) .. max(x) - min(y)
    assert -3.0 <= a[1] and a[2] <= 9.0
    with pytest.raises(ValueError, match="tasks"):
        st.difference_bootstrap_ci([[1.0], [2.0]], [[1.0]], rng=rng)


# --- verdicts on known stores --------------------------------------------------------------------


def test_clear_gain_is_supported_and_clear_loss_contradicts(known: str) -> None:
    t = claims.check_claims(db=known, budget="smoke", reps=2000).table
    prop = row(t, "fig5/Ant/prop")  # no aux 1000 + {0, 10, 20}; prop 1100 + {0, 10, 20}
    assert (prop["verdict"], prop["n_arm"], prop["n_base"]) == ("supported", 3, 3)
    assert prop["diff"] == pytest.approx(100.0) and prop["diff_lo"] > 0 and prop["p_improve"] == 1.0
    caus = row(t, "fig5/HalfCheetah/caus")  # claimed to help; stored 100 lower
    assert caus["verdict"] == "contradicted" and caus["diff"] == pytest.approx(-100.0) and caus["diff_hi"] < 0
    assert caus["p_improve"] == 0.0
    predict = row(t, "fig5/Ant/predict")  # within 0.1% of no aux: inside the 10% margin
    assert predict["verdict"] == "supported" and predict["margin"] == pytest.approx(101.0)


def test_overlapping_noise_is_inconclusive(known: str) -> None:
    t = claims.check_claims(db=known, budget="smoke", reps=2000).table
    caus = row(t, "fig5/Humanoid/caus")  # 300 + {-20, 0, 20} vs 300 + {0, 10, 20}
    assert caus["verdict"] == "inconclusive" and caus["diff_lo"] < 0 < caus["diff_hi"]
    assert caus["why"] == "CI overlaps 0"
    tc = row(t, "fig5/Ant/tc")  # "no gain": {1000, 1010} (seed 2 failed) vs {1000, 1010, 1020}
    assert (tc["n_arm"], tc["diff"], tc["verdict"]) == (2, -5.0, "supported")


def test_missing_study_and_cells_are_listed_with_their_commands(known: str) -> None:
    res = claims.check_claims(db=known, reps=500)  # no --budget: the smoke runs are read
    t = res.table
    assert row(t, "fig4/actor")["verdict"] == "missing"
    assert row(t, "fig5/HumanoidStandup/tc")["verdict"] == "missing"
    assert set(t[t["study"] != "individual-losses"]["verdict"]) <= {"missing", "not scored"}
    assert (
        "actor-critic: no runs in the store (5 claims, figure4); "
        "run roboaux study run actor-critic --budget smoke" in res.missing
    )
    assert (
        "individual-losses@smoke HumanoidStandup-v5 / tc: 0 of 3 runs scored; run roboaux study run "
        "individual-losses --budget smoke --env HumanoidStandup-v5" in res.missing
    )
    assert (
        "individual-losses@smoke Ant-v5 / tc: 2 of 3 runs scored (1 failed); run roboaux study run "
        "individual-losses --budget smoke --env Ant-v5" in res.missing
    )
    assert not any("Ant-v5 / prop" in m for m in res.missing)


def test_no_store_at_all_and_no_claims_study(tmp_path: Path) -> None:
    with pytest.raises(NothingToDraw, match="there is no store at"):
        claims.check_claims(db=f"sqlite:///{tmp_path / 'none.sqlite'}")
    url = init_db(f"sqlite:///{tmp_path / 'empty.sqlite'}")
    with pytest.raises(NothingToDraw, match="holds no runs of the claims' studies") as e:
        claims.check_claims(db=url, budget="quick")
    assert any("run roboaux study run normalisers --budget quick" in m for m in e.value.missing)


def test_one_seed_gives_no_verdict_and_profiles_are_not_mixed(tmp_path: Path) -> None:
    url = init_db(f"sqlite:///{tmp_path / 's.sqlite'}")
    arms = {
        f"{n}, {a}": {"norm.name": n, "aux.losses": ls}
        for n in ("none", "clip", "initial", "continuous")
        for a, ls in (("caus", ["caus"]), ("no aux", []))
    }
    store_study(
        url,
        "normalisers",
        arms,
        ["Humanoid-v5"],
        lambda a, e, s: 100.0 if "no aux" in a else 900.0,
        seeds=(0,),
    )
    code = {k: {**v, "fidelity.profile": "code"} for k, v in arms.items()}
    with RunStore(url) as store:  # the same study under the code profile: other jobs, never averaged in
        cfgs = [
            cfg("Humanoid-v5", list(o["aux.losses"]), s, **rest(o)) for o in code.values() for s in (0, 1, 2)
        ]
        store.add_jobs(cfgs, "normalisers@smoke+code", [a for a in code for _ in range(3)])
    res = claims.check_claims(db=url, reps=500)
    cont = row(res.table, "fig8/continuous")
    assert (
        cont["verdict"] == "inconclusive"
        and cont["diff"] == 800.0
        and (cont["n_arm"], cont["n_base"]) == (1, 1)
    )
    assert "no spread" in str(cont["why"])
    assert "normalisers@smoke: 24 runs under profile 'code' not read (--profile code)" in res.missing
    coded = claims.check_claims(db=url, profile="code", reps=500)
    assert row(coded.table, "fig8/continuous")["verdict"] == "missing"  # code runs: none finished
    assert any(m.endswith("--budget smoke --profile code --env Humanoid-v5") for m in coded.missing)


def test_labels_other_than_the_files_fall_back_to_the_config_roles(tmp_path: Path) -> None:
    url = init_db(f"sqlite:///{tmp_path / 'r.sqlite'}")
    arms = {"no aux": {"aux.losses": []}, "actor": {"aux.losses": ["caus"], "aux.apply_to": "actor"}}
    arms |= {"critic": {"aux.losses": ["caus"], "aux.apply_to": "critic"}}
    arms |= {"both": {"aux.losses": ["caus"], "aux.apply_to": "both"}}
    gain = {"no aux": 0.0, "actor": 50.0, "critic": 50.0, "both": 200.0}
    store_study(
        url,
        "actor-critic",
        arms,
        ["Humanoid-v5"],
        lambda a, e, s: gain[a] + 5 * s,
        labels=lambda a: f"my {a}",
    )
    t = claims.check_claims(db=url, reps=2000).table
    assert row(t, "fig4/both>actor")["verdict"] == "supported"
    assert row(t, "fig4/actor")["diff"] == pytest.approx(50.0)


def test_report_files_are_reproducible(known: str, tmp_path: Path) -> None:
    res, _ = claims_report.claims_report(db=known, budget="smoke", reps=500, out=tmp_path)
    assert [p.name for p in res.paths] == ["claims.md", "claims.csv"]
    text = (tmp_path / "claims.md").read_text()
    assert "## Figure 5 (`individual-losses`: individual-losses@smoke)" in text
    assert "| fig5/Ant/prop | prop vs no aux | helps | 100.0 [" in text
    assert "“proportionality task addition is significantly improving" in text
    assert "The thesis' claims are about 1M steps" in text and "## Missing runs" in text
    first = (tmp_path / "claims.csv").read_text()
    claims_report.claims_report(db=known, budget="smoke", reps=500, out=tmp_path)
    assert (tmp_path / "claims.csv").read_text() == first
    claims_report.claims_report(db=known, reps=500, out=tmp_path)  # no --budget: the budget read is named
    assert "Profile `thesis` · budget `smoke` · " in (tmp_path / "claims.md").read_text()


def test_report_all_writes_the_claims_and_indexes_them(
    known: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from roboaux_lab.reports import index, make

    monkeypatch.setattr(make, "renders", lambda **kw: make.Result("figure3"))  # no MuJoCo needed here
    report = index.report_all(db=known, out=tmp_path, reps=200)
    assert "claims" in {r.name for r in report.results} and (tmp_path / "claims.md").exists()
    text = (tmp_path / "index.md").read_text()
    assert "## The thesis' claims, checked\n" in text and "[claims.md](claims.md) · also: claims.csv" in text
    assert (
        "- actor-critic: no runs in the store (5 claims, figure4); run roboaux study run actor-critic" in text
    )
    empty = init_db(f"sqlite:///{tmp_path / 'empty.sqlite'}")
    report = index.report_all(db=empty, out=tmp_path / "empty", reps=200)
    assert "claims" in report.skipped and "## claims\n" in (tmp_path / "empty" / "index.md").read_text()
