"""``--profile`` on the figures: which store study is read, what the figure says about it, and
figure 8 drawing the "initial, no aux" arm from the job it shares with "none, no aux"."""

from __future__ import annotations

import numpy as np
import pytest
from profile_helpers import SHIFT, build_profiles
from report_helpers import EPOCHS, SEEDS, value

from roboaux_lab.reports import figures, frames, loading


@pytest.fixture(scope="module")
def url(tmp_path_factory: pytest.TempPathFactory) -> str:
    return build_profiles(f"sqlite:///{tmp_path_factory.mktemp('profile-option') / 'store.sqlite'}")


def test_the_default_is_the_study_files_own_profile(url: str) -> None:
    data = loading.load_study("individual-losses", url)
    assert (data.study, data.profile) == ("individual-losses@smoke", "thesis")  # never the +code runs
    code = loading.load_study("individual-losses", url, "code")  # the file's budget first, as without
    assert (code.study, code.profile, set(code.runs["budget"])) == (
        "individual-losses+code",
        "code",
        {"full"},
    )
    smoke = loading.load_study("individual-losses@smoke", url, "code")
    assert (smoke.study, set(smoke.runs["profile"])) == ("individual-losses@smoke+code", {"code"})
    assert loading.load_study("individual-losses@smoke", url, "thesis").study == "individual-losses@smoke"
    assert loading.load_study("individual-losses@smoke+code", url).profile == "code"


def test_a_profile_without_runs_says_so_and_how_to_make_them(url: str) -> None:
    with pytest.raises(loading.NothingToDraw) as info:
        loading.load_study("joint-losses", url, "code")
    message = str(info.value)
    assert "no runs of study 'joint-losses' under profile code" in message
    assert message.endswith("run roboaux study run joint-losses --profile code")


def test_a_figure_drawn_from_code_runs_says_so_and_plots_them(url: str) -> None:
    cs = frames.figure5_frames(loading.load_study("individual-losses@smoke", url, "code"))
    assert cs.profile == "code"
    fig = figures.curves_figure(cs)
    (legend,) = fig.legends
    assert legend.get_title().get_text() == "profile: code"
    ant = next(ax for ax in fig.axes if ax.get_title() == "Ant-v5")
    tc = next(line for line in ant.get_lines() if line.get_label() == "tc")
    mean = [np.mean([value("tc", s, e) + SHIFT["code"] for s in SEEDS]) for e in range(1, EPOCHS + 1)]
    np.testing.assert_allclose(tc.get_ydata(), mean)
    thesis = figures.curves_figure(frames.figure5_frames(loading.load_study("individual-losses", url)))
    assert thesis.legends[0].get_title().get_text() == "profile: thesis"


def test_figure8_draws_initial_no_aux_from_the_job_it_shares_with_none(url: str) -> None:
    data = loading.load_study("normalisers", url)
    assert data.study == "normalisers@smoke" and data.spec is not None
    shared = data.runs[data.runs["arm"].isin(["none, no aux", "initial, no aux"])]
    assert len(shared) == 2 and shared["job"].nunique() == 1  # one job, both arms linked
    cs = frames.figure8_frames(data)
    assert cs.panels[:4] == ["none", "clip", "initial", "continuous"]
    cells = {(c.panel, c.label): c for c in cs.cells}
    assert cells[("initial", "no aux")].plotted == 1 and cells[("initial", "no aux")].complete
    reward = cs.summary[cs.summary["key"] == "rollout/return_history"]
    for norm in ("none", "initial"):
        rows = reward[(reward["panel"] == norm) & (reward["label"] == "no aux")].sort_values("epoch")
        np.testing.assert_allclose(rows["mean"], np.arange(1, EPOCHS + 1))  # the none job's values
    assert not any("initial / no aux" in m for m in cs.missing)
    assert figures.figure8(cs).legends[0].get_title().get_text() == "profile: thesis"
