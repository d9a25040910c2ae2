"""`roboaux report ...` through Typer's CliRunner: files written, missing lines, exit codes."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from roboaux_lab.commands.report import report_app

runner = CliRunner()


def invoke(*args: str):
    return runner.invoke(report_app, list(args), catch_exceptions=False)


def test_figure5_writes_a_png_and_lists_missing_cells(store_url: str, tmp_path: Path) -> None:
    res = invoke("figure5", "--db", store_url, "--out", str(tmp_path))
    assert res.exit_code == 0, res.output
    assert (tmp_path / "figure5.png").read_bytes()[:4] == b"\x89PNG"
    assert f"wrote {tmp_path / 'figure5.png'}" in res.output
    assert (
        "missing: figure5 HalfCheetah-v5 / no aux: no runs; run roboaux study run individual-losses --env "
        "HalfCheetah-v5" in res.output
    )


def test_bad_input_is_one_line_and_exit_2(store_url: str, tmp_path: Path) -> None:
    res = invoke("figure5", "--db", store_url, "--out", str(tmp_path), "--key", "eval/nope")
    assert res.exit_code == 2
    assert (
        "unknown key 'eval/nope'" in res.output
        and "stored keys: grads/actor, rollout/return_history" in res.output
    )
    assert "Traceback" not in res.output
    res = invoke("figure6", "--db", store_url, "--out", str(tmp_path), "--band", "sem")
    assert res.exit_code == 2 and "unknown band 'sem'; valid: t68, std, ci95" in res.output


def test_empty_store_says_so_and_exits_1(empty_url: str, tmp_path: Path) -> None:
    res = invoke("figure4", "--db", empty_url, "--out", str(tmp_path))
    assert res.exit_code == 1
    assert "holds no runs; run roboaux study run actor-critic" in res.output
    assert not list(tmp_path.glob("*.png"))


def test_study_override_and_formats(store_url: str, tmp_path: Path) -> None:
    res = invoke(
        "figure6",
        "--study",
        "individual-losses",
        "--db",
        store_url,
        "--out",
        str(tmp_path),
        "--format",
        "svg",
        "--format",
        "pdf",
    )
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figure6.pdf", "figure6.svg"]
    assert "figure6 Ant-v5 / all: no runs" in res.output


def test_table1_and_stats(store_url: str, tmp_path: Path) -> None:
    res = invoke("table1", "--db", store_url, "--out", str(tmp_path), "--csv")
    assert res.exit_code == 0, res.output
    assert "| Layers' width | 64 | 64 | net.width |  |" in (tmp_path / "table1.md").read_text()
    assert (tmp_path / "table1.csv").exists()
    res = invoke("stats", "--db", store_url, "--out", str(tmp_path), "--reps", "200")
    assert res.exit_code == 0, res.output
    assert "Seeds per cell: 3" in res.output and "| Ant-v5 | tc | 3 |" in res.output
    assert (tmp_path / "stats.md").exists() and (tmp_path / "stats.csv").exists()
    # same seed, same file
    first = (tmp_path / "stats.csv").read_text()
    invoke("stats", "--db", store_url, "--out", str(tmp_path), "--reps", "200")
    assert (tmp_path / "stats.csv").read_text() == first


@pytest.mark.mujoco
def test_all_writes_the_index(store_url: str, tmp_path: Path) -> None:
    res = invoke("all", "--db", store_url, "--out", str(tmp_path))
    assert res.exit_code == 0, res.output
    names = {p.name for p in tmp_path.iterdir()}
    assert {f"figure{i}.png" for i in range(1, 9)} <= names
    assert {"index.md", "table1.md", "stats.md", "stats-joint-losses.md"} <= names
    index = (tmp_path / "index.md").read_text()
    assert "![figure5](figure5.png)" in index
    assert "## Provenance of the runs drawn" in index and "| git_commit |" in index
    assert "- figure5 Humanoid-v5 / caus: 3 of 5 runs plotted (1 failed, 1 pending)" in index


def test_all_on_an_empty_store(empty_url: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from roboaux_lab.reports import make

    monkeypatch.setattr(make, "renders", lambda **kw: make.Result("figure3"))  # no MuJoCo needed here
    res = invoke("all", "--db", empty_url, "--out", str(tmp_path))
    assert res.exit_code == 1
    assert "holds no runs to draw" in res.output
    index = (tmp_path / "index.md").read_text()
    assert "**Not drawn:** the store at" in index and (tmp_path / "figure1.png").exists()


def test_a_study_with_nothing_finished(empty_url: str, tmp_path: Path) -> None:
    from report_helpers import cfg

    from roboaux_lab.db import RunStore

    with RunStore(empty_url) as st:
        st.add_jobs([cfg("Ant-v5", [], 0), cfg("Ant-v5", ["tc"], 0)], "individual-losses", ["no aux", "tc"])
    res = invoke("figure5", "--db", empty_url, "--out", str(tmp_path))
    assert res.exit_code == 1
    assert (
        "missing: figure5 Ant-v5 / tc: nothing plotted (1 pending); run roboaux study run individual-losses "
        "--env Ant-v5" in res.output
    )
    assert "figure5: no finished runs to draw in study 'individual-losses'" in res.output
