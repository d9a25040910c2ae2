"""Table 1 from the stored configs, and the 'does it help?' table against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from report_helpers import EPOCHS, SEEDS, value

from roboaux_lab.reports import loading, scores, tables


def test_table1_reads_the_configs_of_the_plotted_runs(store_url: str) -> None:
    runs, studies = tables.plotted_runs(None, store_url)
    assert studies == ["actor-critic", "individual-losses", "joint-losses", "normalisers"]
    assert (runs["state"] == "succeeded").all() and runs["job"].is_unique
    t = tables.table1(runs).set_index("hyperparameter")
    assert t.loc["Layers' width", "runs"] == "64" and t.loc["Layers' width", "note"] == ""
    assert t.loc["Epochs", "runs"] == str(EPOCHS) and t.loc["Epochs", "note"] == "differs from the thesis"
    assert t.loc["Tau (τ)", "runs"] == "0.001" and t.loc["Tau (τ)", "note"] == ""
    assert t.loc["Observations normalization (clip)", "runs"] == "True (clip ±5)"
    assert (
        "continuous (" in t.loc["Loss normaliser", "runs"]
        and "clip (4 runs)" in t.loc["Loss normaliser", "runs"]
    )
    text = tables.table1_markdown(runs, studies)
    assert "| Actor learning rate | 1e-4 | 0.0001 | ddpg.actor_lr |  |" in text
    assert "| aux.apply_to |" in text  # a factor of the studies


def scores_frame() -> pd.DataFrame:
    rows = [("E", "no aux", s, v) for s, v in enumerate([1.0, 2.0, 3.0])]
    rows += [("E", "tc", s, v) for s, v in enumerate([0.0, 1.5, 2.0])]
    rows += [("F", "no aux", s, v) for s, v in enumerate([5.0, 5.0])]
    rows += [("F", "tc", s, v) for s, v in enumerate([6.0, 4.0, math.nan])]  # a NaN score is left out
    return pd.DataFrame(rows, columns=["env", "label", "seed", "score"])


def test_score_table_by_hand() -> None:
    t = scores.score_table(scores_frame(), reps=400, seed=3)
    e_tc = t[(t["env"] == "E") & (t["arm"] == "tc")].iloc[0]
    assert e_tc["n"] == 3 and e_tc["mean"] == pytest.approx(3.5 / 3) and e_tc["iqm"] == pytest.approx(3.5 / 3)
    # tc [0, 1.5, 2] vs no aux [1, 2, 3]: 1.5 > 1, 2 > 1, 2 = 2 -> 2.5 / 9
    assert e_tc["p_improve"] == pytest.approx(2.5 / 9)
    assert e_tc["mean_lo"] <= e_tc["mean"] <= e_tc["mean_hi"]
    f_tc = t[(t["env"] == "F") & (t["arm"] == "tc")].iloc[0]
    assert f_tc["n"] == 2 and f_tc["p_improve"] == pytest.approx(0.5)  # 6 > 5 twice, 4 < 5 twice
    assert math.isnan(t[(t["env"] == "E") & (t["arm"] == "no aux")].iloc[0]["p_improve"])
    agg = t[t["env"] == "all envs (2)"].iloc[0]
    assert agg["arm"] == "tc" and agg["p_improve"] == pytest.approx((2.5 / 9 + 0.5) / 2)
    again = scores.score_table(scores_frame(), reps=400, seed=3)
    pd.testing.assert_frame_equal(t, again)  # same seed, same numbers


def test_stats_from_the_store(store_url: str) -> None:
    data = loading.load_study("individual-losses", store_url)
    final = scores.final_frame(data, last=2)
    ant_tc = final[(final["env"] == "Ant-v5") & (final["label"] == "tc")].sort_values("seed")
    np.testing.assert_allclose(ant_tc["score"], [np.mean([value("tc", s, e) for e in (3, 4)]) for s in SEEDS])
    t = scores.score_table(final, reps=200)
    assert t[(t["env"] == "Ant-v5") & (t["arm"] == "tc")]["p_improve"].item() == 1.0  # tc is 100 above
    md = scores.score_markdown(
        t, study="individual-losses", key="rollout/return_history", last=2, reps=200, seed=0
    )
    assert "With fewer than 4 runs the IQM trims nothing" in md and "(10 for n = 3)" in md
