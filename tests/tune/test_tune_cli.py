"""``roboaux tune run / status / best`` and ``report tune`` through the CLI, on the fake executor:
the trial lines, the status table, the best study file's round trip through ``study show``, and
bad input as one red line with exit code 2."""

from __future__ import annotations

from pathlib import Path

import pytest
from sweep_helpers import good_sweep, write_sweep
from typer.testing import CliRunner

from roboaux_lab.commands.app import app
from roboaux_lab.studies import expand, load_study
from roboaux_lab.studies.sweep import load_sweep
from roboaux_lab.tune.results import load_results

WIDE = {"COLUMNS": "250"}


def _run(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(app, list(args), env=WIDE)
    return result.exit_code, result.output


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    data = good_sweep(trials=4, base={"aux.losses": ["caus", "tc"], "loop.epochs": 4}, pruner="none")
    write_sweep(tmp_path, data, "sw")
    (tmp_path / "sw.toml").write_text(
        (tmp_path / "sw.toml").read_text().replace('name = "x"\n', 'name = "sw"\n')
    )
    return tmp_path


def _args(folder: Path, *extra: str) -> list[str]:
    return ["sw", "--studies-dir", str(folder), "--db", str(folder / "db" / "store.sqlite"), *extra]


def test_run_status_best_and_report(folder: Path) -> None:
    code, out = _run("tune", "run", *_args(folder, "--executor", "fake", "--poll", "0"))
    assert code == 0, out
    assert (
        "trial 0 (defaults) started: aux.weights.caus=1, aux.lam=10, net.width=64, norm.name=continuous"
        in out
    )
    assert out.count(" COMPLETE: ") == 4
    assert (
        "sw beside " in out and "4 of 4 trials (4 complete)" in out and "dashboard: optuna-dashboard " in out
    )
    results = load_results(load_sweep(folder / "sw.toml"), str(folder / "db" / "store.sqlite"))
    code, out = _run("tune", "status", *_args(folder))
    assert code == 0, out
    for t in results.trials:  # each trial with its state and value; its job hashes with --jobs
        assert f"{t.value:.4g}" in out and t.jobs[0][:8] not in out
    assert "no aux (reference, not a trial): Pendulum-v1 " in out and "tune status sw --jobs" in out
    code, out = _run("tune", "status", *_args(folder, "--jobs"))
    assert code == 0 and all(" ".join(j[:8] for j in t.jobs) in out for t in results.trials), out

    best = results.best
    assert best is not None
    target = folder / "sw-best.toml"
    code, out = _run("tune", "best", *_args(folder, "--write", str(target), "--seeds", "0-3"))
    assert code == 0 and f"wrote {target}" in out, out
    # 0, 1 are the sweep's seeds (its best won there): the hint names them and fresh ones
    assert "note: seeds 0, 1 are the sweep's own" in out and "--seeds 2-6" in out, out
    spec = load_study(target)
    if best.label == "defaults":  # the untuned values won: one arm for both
        assert [a.label for a in spec.arms] == [f"best = defaults (trial {best.number})", "no aux"]
    else:
        assert [a.label for a in spec.arms] == [f"best (trial {best.number})", "defaults", "no aux"]
    assert spec.seeds == (0, 1, 2, 3) and spec.budget == "smoke" and spec.name == "sw-best"
    # the study's best-arm jobs at the sweep's seeds are the best trial's own jobs (one hash)
    jobs = {j.hash for j in expand(spec) if j.arm == spec.arms[0].label and j.seed in (0, 1)}
    assert jobs == set(best.jobs)
    code, out = _run("study", "show", str(target))
    assert code == 0 and "x 1 env x 4 seeds" in out, out
    code, out = _run("tune", "best", *_args(folder, "--write", str(folder / "fresh.toml"), "--seeds", "5-6"))
    assert code == 0 and "note:" not in out, out  # seeds the sweep never saw: nothing to warn of

    code, out = _run("report", "tune", *_args(folder, "--out", str(folder / "reports")))
    assert code == 0 and (folder / "reports" / "tune-sw.png").is_file(), out


def test_bad_input_is_one_line_and_exit_2(folder: Path) -> None:
    code, out = _run("tune", "status", *_args(folder))
    assert code == 2 and "error: no sweep 'sw' beside " in out and "run `roboaux tune run sw`" in out
    code, out = _run("tune", "best", *_args(folder, "--write", str(folder / "b.toml")))
    assert code == 2 and "error: no sweep 'sw'" in out
    code, out = _run("tune", "run", *_args(folder, "--executor", "ray"))
    assert code == 2 and "--executor: unknown executor 'ray'; valid: pool, dask, fake" in out
    code, out = _run("tune", "run", *_args(folder, "--workers", "0"))
    assert code == 2 and "--workers must be at least 1, got 0" in out
    code, out = _run("tune", "run", *_args(folder, "--executor", "dask"))
    assert code == 2 and "--executor dask needs --scheduler tcp://HOST:8786" in out
    code, out = _run("tune", "run", *_args(folder, "--executor", "dask", "--scheduler", "udp://h"))
    assert code == 2 and "--scheduler 'udp://h': give a Dask scheduler address" in out
    assert not (folder / "db").exists()  # nothing stored
    code, out = _run("tune", "run", *_args(folder, "--budget", "tiny"))
    assert code == 2 and "--budget: unknown budget 'tiny'" in out
    code, out = _run("study", "show", "sw", "--studies-dir", str(folder))
    assert code == 2 and "a sweep ([search]), not a study: run it with `roboaux tune run sw`" in out
    (folder / "bad.toml").write_text('envs = ["Pendulum-v1"]\nseeds = [0]\n[search]\n"aux.lamb" = 1\n')
    code, out = _run("tune", "run", "bad", "--studies-dir", str(folder), "--executor", "fake")
    assert code == 2 and "bad.toml: search.aux.lamb: unknown config key 'aux.lamb'" in out
    assert out.count("\n") == 1
    code, out = _run("tune", "list", "--studies-dir", str(folder))
    assert code == 0 and "sw  4 trials of aux.weights.caus" in out and "invalid:" in out


def test_best_and_report_before_any_trial_has_a_value(folder: Path) -> None:
    from roboaux_lab.db import init_db
    from roboaux_lab.tune import FakeExecutor, Tuner
    from roboaux_lab.tune.fake import demo_curve

    url = init_db(f"sqlite:///{folder / 'db' / 'store.sqlite'}")
    fake = FakeExecutor(url, demo_curve, diverges=lambda cfg, epoch: bool(cfg.aux.losses) and epoch == 2)
    Tuner(load_sweep(folder / "sw.toml"), url, fake, trials=2).run()
    code, out = _run("tune", "best", *_args(folder, "--write", str(folder / "b.toml")))
    assert code == 2 and "error: sweep 'sw' has no completed trial yet: nothing to write" in out
    assert not (folder / "b.toml").exists()
    code, out = _run("report", "tune", *_args(folder, "--out", str(folder / "r")))
    assert code == 1 and "nothing to draw: sweep 'sw' has no trial with a value yet" in out
    code, out = _run("tune", "status", *_args(folder))
    assert code == 0 and out.count("diverged: non-finite actor or critic loss in epoch 2") == 2


def test_study_list_names_the_sweeps_it_leaves_to_tune(folder: Path) -> None:
    code, out = _run("study", "list", "--studies-dir", str(folder))
    assert code == 0 and "sweeps (roboaux tune list, roboaux tune run NAME): sw" in out
    (folder / "sw.toml").unlink()
    code, out = _run("study", "list", "--studies-dir", str(folder))
    assert code == 0 and "sweeps" not in out
