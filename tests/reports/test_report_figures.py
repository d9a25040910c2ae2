"""What the figures draw, read back from the Axes: titles, legends, means, band edges, colours."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from report_helpers import EPOCHS, SEEDS, t_84_df2, value

from roboaux_lab.reports import figures, frames, loading, make
from roboaux_lab.reports.palette import FIXED


def legend_texts(fig: Figure) -> list[str]:
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    return [t.get_text() for leg in legends for t in leg.get_texts()]


def panel(fig: Figure, title: str):
    (ax,) = [ax for ax in fig.axes if ax.get_title() == title]
    return ax


def expected_band(arm: str, band: str = "t68") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """By hand: mean over seeds 0, 1, 2 and mean +- sem * t.ppf(0.84, 2) (or sd, or t.ppf(0.975, 2))."""
    vals = np.array([[value(arm, s, e) for s in SEEDS] for e in range(1, EPOCHS + 1)])
    mean = vals.mean(axis=1)
    sd = vals.std(axis=1, ddof=1)  # seeds sit at +0, +1, +4: sd = sqrt(13/3) at every epoch
    half = {"t68": sd / math.sqrt(3) * t_84_df2(), "std": sd, "ci95": sd / math.sqrt(3) * 4.302652729911275}[
        band
    ]
    return mean, mean - half, mean + half


def band_edges(ax, colour: str) -> tuple[np.ndarray, np.ndarray]:
    (poly,) = [
        c
        for c in ax.collections
        if isinstance(c, PolyCollection) and np.allclose(c.get_facecolor()[0][:3], to_rgba(colour)[:3])
    ]
    verts = np.concatenate([p.vertices for p in poly.get_paths()])
    xs = np.arange(1, EPOCHS + 1)
    lo = np.array([verts[np.isclose(verts[:, 0], x), 1].min() for x in xs])
    hi = np.array([verts[np.isclose(verts[:, 0], x), 1].max() for x in xs])
    return lo, hi


@pytest.fixture(scope="module")
def fig5(store_url: str) -> tuple[Figure, frames.CurveSet]:
    cs = frames.figure5_frames(loading.load_study("individual-losses", store_url))
    return figures.curves_figure(cs), cs


def test_figure5_panels_legend_means_and_bands(fig5: tuple[Figure, frames.CurveSet]) -> None:
    fig, _ = fig5
    titles = [ax.get_title() for ax in fig.axes if ax.get_visible()]
    assert titles == ["Ant-v5", "HalfCheetah-v5", "Humanoid-v5", "HumanoidStandup-v5"]
    assert legend_texts(fig) == ["no aux", "tc", "caus"]  # roles from the configs, not the arm labels
    ant = panel(fig, "Ant-v5")
    lines = {line.get_label(): line for line in ant.get_lines()}
    assert set(lines) == {"no aux", "tc", "caus"}
    for arm in ("no aux", "tc", "caus"):
        mean, lo, hi = expected_band(arm)
        np.testing.assert_allclose(lines[arm].get_xdata(), np.arange(1, EPOCHS + 1))
        np.testing.assert_allclose(lines[arm].get_ydata(), mean)
        assert to_rgba(lines[arm].get_color()) == to_rgba(FIXED[arm])
        got_lo, got_hi = band_edges(ant, FIXED[arm])
        np.testing.assert_allclose(got_lo, lo)
        np.testing.assert_allclose(got_hi, hi)
    assert ant.get_xlabel() == "epochs" and ant.get_ylabel() == "cumulative reward"


def test_figure5_says_what_is_missing(fig5: tuple[Figure, frames.CurveSet]) -> None:
    fig, cs = fig5
    cheetah = panel(fig, "HalfCheetah-v5")
    assert not cheetah.get_lines()
    text = " ".join(t.get_text() for t in cheetah.texts).replace("\n", " ")
    assert "no runs: roboaux study run individual-losses --env HalfCheetah-v5" in text
    footer = fig.get_supxlabel()
    assert "missing: Ant-v5: prop, repeat, predict; Humanoid-v5: tc, prop, repeat, predict" in footer
    assert "Humanoid-v5 / caus: 3 of 5 runs plotted (1 failed, 1 pending)" in footer
    assert "mean over 3 seeds; band: 68% t-interval of the mean" in footer
    missing = cs.missing
    assert "figure5 Ant-v5 / prop: no runs; run roboaux study run individual-losses --env Ant-v5" in missing
    assert "figure5 Humanoid-v5 / caus: 3 of 5 runs plotted (1 failed, 1 pending)" in missing


@pytest.mark.parametrize("band", ["std", "ci95"])
def test_other_bands(store_url: str, band: str) -> None:
    cs = frames.figure5_frames(loading.load_study("individual-losses", store_url), band=band)
    rows = cs.summary[(cs.summary["panel"] == "Ant-v5") & (cs.summary["label"] == "tc")]
    _, lo, hi = expected_band("tc", band)
    np.testing.assert_allclose(rows["lower"], lo)
    np.testing.assert_allclose(rows["upper"], hi)
    assert rows["n"].tolist() == [3] * EPOCHS


def test_figure4_roles_from_apply_to(store_url: str) -> None:
    cs = frames.figure4_frames(loading.load_study("actor-critic", store_url))
    fig = figures.curves_figure(cs)
    assert [ax.get_title() for ax in fig.axes] == ["Humanoid-v5"]
    assert legend_texts(fig) == ["no aux", "caus (actor)", "caus (critic)", "caus (both)"]
    lines = {line.get_label(): line.get_ydata() for line in fig.axes[0].get_lines()}
    np.testing.assert_allclose(lines["caus (critic)"], 2.0 * np.arange(1, EPOCHS + 1))
    # the no-aux job is the same config as individual-losses' Humanoid seed 0: one job, its curve
    np.testing.assert_allclose(lines["no aux"], [value("no aux", 0, e) for e in range(1, EPOCHS + 1)])
    assert not [c for c in fig.axes[0].collections if isinstance(c, PolyCollection)]  # one seed: no band
    assert "one seed per curve: no band" in fig.get_supxlabel()


def test_figure6_and_7(store_url: str) -> None:
    data = loading.load_study("joint-losses", store_url)
    fig6 = figures.curves_figure(frames.figure6_frames(data))
    assert legend_texts(fig6) == ["no aux", "all"]
    hum = panel(fig6, "Humanoid-v5")
    means = {line.get_label(): line.get_ydata() for line in hum.get_lines()}
    np.testing.assert_allclose(
        means["all"], [np.mean([value("all", s, e) for s in (1, 2)]) for e in range(1, 5)]
    )
    sc = frames.figure7_frames(data)
    assert sc.seeds == [1, 2] and sc.aux_keys["caus"] == "aux/critic/caus"
    fig7 = figures.figure7(sc)
    assert [ax.get_title() for ax in fig7.axes] == ["Humanoid-v5: all", "tc", "prop", "caus", "repeat"]
    assert legend_texts(fig7) == ["seed 1", "seed 2"]
    caus = panel(fig7, "caus")
    by_seed = {line.get_label(): line.get_ydata() for line in caus.get_lines()}
    np.testing.assert_allclose(by_seed["seed 2"], [3 * 2 / e for e in range(1, 5)])  # (i+1) * seed / epoch
    top = panel(fig7, "Humanoid-v5: all")
    np.testing.assert_allclose(top.get_lines()[0].get_ydata(), [value("all", 1, e) for e in range(1, 5)])


def test_figure8_norms_and_gradients(store_url: str) -> None:
    cs = frames.figure8_frames(loading.load_study("normalisers", store_url))
    assert cs.panels == ["none", "clip", "initial", "continuous"]
    fig = figures.figure8(cs)
    assert legend_texts(fig) == ["no aux", "caus"]
    assert [ax.get_title() for ax in fig.axes[:4]] == ["none", "clip", "initial", "continuous"]
    # row 0 = actor grads, column 1 = clip; seeds 0, 1 give 1e-3 and 2e-3: mean 1.5e-3
    actor_clip = fig.axes[1]
    lines = {line.get_label(): line.get_ydata() for line in actor_clip.get_lines()}
    np.testing.assert_allclose(lines["caus"], [1.5e-3] * EPOCHS)
    aux_none = fig.axes[2 * 4 + 0]
    assert [line.get_label() for line in aux_none.get_lines()] == ["caus"]  # no aux has no aux gradient
    assert "figure8 initial / no aux: no runs; run roboaux study run normalisers" in cs.missing


def test_make_writes_requested_formats(store_url: str, tmp_path: Path) -> None:
    res = make.figure("figure6", db=store_url, formats=["png", "pdf", "svg"], out=tmp_path)
    assert [p.name for p in res.paths] == ["figure6.png", "figure6.pdf", "figure6.svg"]
    assert all(p.stat().st_size > 1000 for p in res.paths)
    with pytest.raises(make.ReportError, match="unknown format 'gif'"):
        make.figure("figure6", db=store_url, formats=["gif"], out=tmp_path)
    with pytest.raises(make.ReportError, match="unknown figure 'figure9'"):
        make.figure("figure9", db=store_url)
