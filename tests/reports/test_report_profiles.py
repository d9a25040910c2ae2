"""``report profiles``: a study's thesis and code runs overlaid, read back from the figure: panels,
line data (the seed means, code 50 above thesis by construction), line styles, colours, bands,
and the missing cells with the commands that fill them."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from profile_helpers import SHIFT, build_profiles
from report_helpers import EPOCHS, SEEDS, t_84_df2, value

from roboaux_lab.reports import loading
from roboaux_lab.reports.palette import FIXED
from roboaux_lab.reports.profile_figure import line_label, profiles_figure, write_profiles
from roboaux_lab.reports.profiles import ProfileCurves, profiles_frames


@pytest.fixture(scope="module")
def url(tmp_path_factory: pytest.TempPathFactory) -> str:
    return build_profiles(f"sqlite:///{tmp_path_factory.mktemp('profiles') / 'store.sqlite'}")


@pytest.fixture(scope="module")
def drawn(url: str) -> tuple[Figure, ProfileCurves]:
    pc = profiles_frames("individual-losses", url)
    return profiles_figure(pc), pc


def expected(arm: str, profile: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over seeds 0, 1, 2 and mean +- sem * t.ppf(0.84, 2), by hand."""
    vals = np.array([[value(arm, s, e) + SHIFT[profile] for s in SEEDS] for e in range(1, EPOCHS + 1)])
    mean, half = vals.mean(1), vals.std(1, ddof=1) / math.sqrt(3) * t_84_df2()
    return mean, mean - half, mean + half


def band(ax, label: str) -> tuple[np.ndarray, np.ndarray]:
    (poly,) = [c for c in ax.collections if c.get_label() == f"_{label} band"]
    verts = np.concatenate([p.vertices for p in poly.get_paths()])
    xs = np.arange(1, EPOCHS + 1)
    return (
        np.array([verts[np.isclose(verts[:, 0], x), 1].min() for x in xs]),
        np.array([verts[np.isclose(verts[:, 0], x), 1].max() for x in xs]),
    )


def test_the_budget_both_profiles_have_is_drawn_from_each_profiles_store(
    drawn: tuple[Figure, ProfileCurves],
) -> None:
    _, pc = drawn
    assert pc.budget == "smoke"  # the full budget has code runs only
    assert pc.stores == {"thesis": "individual-losses@smoke", "code": "individual-losses@smoke+code"}
    assert pc.panels == ["Ant-v5", "HalfCheetah-v5", "Humanoid-v5"] and pc.labels == ["no aux", "tc"]
    assert pc.seeds[("Ant-v5", "tc", "code")] == 3


def test_each_arm_keeps_its_colour_and_each_profile_its_line_style(
    drawn: tuple[Figure, ProfileCurves],
) -> None:
    fig, _ = drawn
    (ant,) = [ax for ax in fig.axes if ax.get_title() == "Ant-v5"]
    lines = {line.get_label(): line for line in ant.get_lines()}
    assert set(lines) == {line_label(a, p) for a in ("no aux", "tc") for p in ("thesis", "code")}
    for arm in ("no aux", "tc"):
        for profile, ls in (("thesis", "-"), ("code", "--")):
            line = lines[line_label(arm, profile)]
            mean, lo, hi = expected(arm, profile)
            np.testing.assert_allclose(line.get_xdata(), np.arange(1, EPOCHS + 1))
            np.testing.assert_allclose(line.get_ydata(), mean)
            assert line.get_linestyle() == ls and to_rgba(line.get_color()) == to_rgba(FIXED[arm])
            got_lo, got_hi = band(ant, line_label(arm, profile))
            np.testing.assert_allclose(got_lo, lo)
            np.testing.assert_allclose(got_hi, hi)
    gap = lines[line_label("tc", "code")].get_ydata() - lines[line_label("tc", "thesis")].get_ydata()
    np.testing.assert_allclose(gap, 50.0)  # what the code changed, as built


def test_the_legend_and_the_corner_say_what_is_compared(drawn: tuple[Figure, ProfileCurves]) -> None:
    fig, _ = drawn
    (legend,) = fig.legends
    assert [t.get_text() for t in legend.get_texts()] == ["no aux", "tc", "thesis (solid)", "code (dashed)"]
    note = legend.get_title().get_text()  # above the legend, clear of the panels
    study = "study individual-losses, budget smoke"
    assert note == f"profile: thesis vs code; {study}: what the released code's bugs changed"


def test_missing_runs_are_drawn_as_missing_with_their_command(drawn: tuple[Figure, ProfileCurves]) -> None:
    fig, pc = drawn
    cheetah = next(ax for ax in fig.axes if ax.get_title() == "HalfCheetah-v5")
    assert {line.get_label() for line in cheetah.get_lines()} == {"no aux (code)"}
    texts = " ".join(t.get_text().replace("\n", " ") for t in cheetah.texts)
    assert "no thesis runs: roboaux study run individual-losses --budget smoke --env HalfCheetah-v5" in texts
    humanoid = next(ax for ax in fig.axes if ax.get_title() == "Humanoid-v5")
    assert "tc (code)" not in {line.get_label() for line in humanoid.get_lines()}
    assert (
        "profiles Humanoid-v5 / tc (code): no runs; run roboaux study run individual-losses --budget smoke "
        "--profile code --env Humanoid-v5" in pc.missing
    )
    assert "Humanoid-v5: tc (code)" in fig.get_supxlabel()


def test_another_budget_and_a_profile_with_no_runs(url: str) -> None:
    pc = profiles_frames("individual-losses", url, budget="full")
    assert pc.stores == {"thesis": None, "code": "individual-losses+code"}
    assert pc.panels == ["Ant-v5"] and set(pc.summary["profile"]) == {"code"}
    assert "profiles: no thesis runs of individual-losses at budget full; run roboaux study run " \
        "individual-losses --budget full --profile thesis" in pc.missing  # fmt: skip
    with pytest.raises(
        loading.NothingToDraw, match=r"no finished thesis or code runs of study 'joint-losses'"
    ):
        profiles_frames("joint-losses", url)


def test_write_profiles_writes_the_file_and_says_what_it_drew(url: str, tmp_path: Path) -> None:
    res = write_profiles("individual-losses", db=url, out=tmp_path, formats=["png", "svg"])
    assert [p.name for p in res.paths] == ["profiles-individual-losses.png", "profiles-individual-losses.svg"]
    assert all(p.stat().st_size > 10_000 for p in res.paths)
    assert "individual-losses@smoke+code" in res.detail and len(res.runs) == 24  # 12 thesis + 12 code runs


def test_arms_without_a_thesis_colour_get_distinct_ones_in_file_order() -> None:
    from roboaux_lab.reports.palette import DISTINCT, ordered_palette

    labels = ["no aux", "actor", "critic", "both", "tc"]
    colours = ordered_palette(labels)
    assert (colours["no aux"], colours["tc"]) == (FIXED["no aux"], FIXED["tc"])
    assert [colours[a] for a in ("actor", "critic", "both")] == list(DISTINCT[:3])
    assert len(set(colours.values())) == len(labels)
    assert ordered_palette([f"arm {i}" for i in range(30)]).keys() == {f"arm {i}" for i in range(30)}
