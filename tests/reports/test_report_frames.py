"""Arms map to figure roles from their stored configs; labels are only a fallback."""

from __future__ import annotations

import pandas as pd
import pytest

from roboaux_lab.reports import frames, loading, roles
from roboaux_lab.reports.palette import FIXED, arm_colour, arm_order, arm_palette


def row(**kw: object) -> pd.Series:
    return pd.Series(kw)


def test_roles_come_from_the_config() -> None:
    assert roles.role_losses(row(arm="x", **{"aux.losses": ()})) == "no aux"
    assert roles.role_losses(row(arm="x", **{"aux.losses": ("causality",)})) == "caus"
    assert roles.role_losses(row(arm="x", **{"aux.losses": ("tc", "repeat", "prop", "caus")})) == "all"
    assert roles.role_losses(row(arm="x", **{"aux.losses": ("tc", "caus")})) == "caus+tc"
    assert (
        roles.role_apply(row(arm="x", **{"aux.losses": ("caus",), "aux.apply_to": "critic"}))
        == "caus (critic)"
    )
    assert roles.norm_name(row(arm="x", **{"norm.name": "cont_norm"})) == "continuous"


def test_roles_fall_back_to_the_arm_label() -> None:
    assert roles.role_losses(row(arm="prop")) == "prop"
    assert roles.role_losses(row(arm="No Aux")) == "no aux"
    assert roles.norm_name(row(arm="clip + caus")) == "clip"
    assert roles.norm_name(row(arm="init_norm, no aux")) == "initial"


def test_clashing_arms_stay_apart() -> None:
    runs = pd.DataFrame(
        {"arm": ["a", "b", "c"], "env": ["E", "E", "F"], "aux.losses": [("tc",), ("tc",), ("tc",)]}
    )
    assert loading.with_labels(runs, roles.role_losses)["label"].tolist() == ["tc [a]", "tc [b]", "tc"]


def test_env_order_and_versions() -> None:
    assert roles.thesis_env_order(["Humanoid-v4", "Walker2d-v5"]) == [
        "Ant-v5",
        "HalfCheetah-v5",
        "Humanoid-v4",
        "HumanoidStandup-v5",
        "Walker2d-v5",
    ]
    assert roles.env_base("HumanoidStandup-v5") == "HumanoidStandup"


def test_palette_is_the_thesis_order_and_stable() -> None:
    assert [FIXED[a] for a in ("no aux", "tc", "prop", "caus", "repeat", "predict")] == [
        "black",
        "blue",
        "red",
        "lime",
        "cyan",
        "orange",
    ]
    assert arm_colour("caus+tc") == arm_colour("caus+tc")
    pal = arm_palette(["tc", "x1", "x2", "x3"])
    assert pal["tc"] == "blue" and len(set(pal.values())) == 4
    assert arm_palette(["x1"])["x1"] == arm_palette(["x1", "tc"])["x1"]  # independent of the other arms
    assert arm_order(["zz", "caus", "no aux", "all"]) == ["no aux", "caus", "all", "zz"]


def test_empty_and_missing_stores(empty_url: str, tmp_path) -> None:
    with pytest.raises(loading.NothingToDraw, match="holds no runs; run roboaux study run individual-losses"):
        loading.load_study("individual-losses", empty_url)
    with pytest.raises(loading.NothingToDraw, match="there is no store at"):
        loading.load_study("individual-losses", str(tmp_path / "nope.sqlite"))


def test_unknown_study_lists_the_stored_ones(store_url: str) -> None:
    with pytest.raises(
        loading.NothingToDraw, match=r"no runs of study 'nope'.*actor-critic, individual-losses"
    ):
        loading.load_study("nope", store_url)


def test_unknown_key_lists_the_stored_keys(store_url: str) -> None:
    data = loading.load_study("individual-losses", store_url)
    with pytest.raises(frames.ReportError, match="stored keys: grads/actor, rollout/return_history"):
        loading.check_key(data, "eval/return")


def test_a_study_without_runs_falls_back_to_its_budget_variant(tmp_path: object) -> None:
    # `roboaux study run individual-losses --budget smoke` stores `individual-losses@smoke`;
    # `roboaux report figure5` must then draw it (the variant with the most runs).
    from pathlib import Path

    from report_helpers import KEY, cfg, claim_all

    from roboaux_lab.db import RunStore, init_db

    url = f"sqlite:///{Path(str(tmp_path)) / 'v.sqlite'}"
    init_db(url)
    with RunStore(url) as st:
        st.add_jobs([cfg("Ant-v5", [], s) for s in (0, 1)], "individual-losses@smoke", ["no aux"] * 2)
        st.add_jobs([cfg("Ant-v5", [], 5)], "individual-losses@quick", ["no aux"])
        claim_all(st, "individual-losses@smoke", lambda c, e: {KEY: float(e)})
        claim_all(st, "individual-losses@quick", lambda c, e: {KEY: float(e)})
    data = loading.load_study("individual-losses", url)
    assert data.study == "individual-losses@smoke"
    assert sorted(data.runs["seed"]) == [0, 1]
    with pytest.raises(loading.NothingToDraw, match="individual-losses@smoke"):
        loading.load_study("joint-losses", url)
