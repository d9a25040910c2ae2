"""``tune status``'s table (``tune_output.status``) at 80 and 120 columns: one line a trial with a
column per searched key (3 significant digits), job hashes only with ``jobs``, the reasons below
the table, and every value still there. The results are built here, as ``load_results`` gives them
(a sweep of the five keys the HalfCheetah sweep tunes, log-uniform values over its ranges)."""

from __future__ import annotations

import hashlib
import io
import math
import random
from pathlib import Path

import pytest
from rich.console import Console
from sweep_helpers import good_sweep, write_sweep

from roboaux_lab.commands.tune_output import param_headers, status
from roboaux_lab.studies.sweep import SweepSpec, load_sweep
from roboaux_lab.tune.objective import Cell
from roboaux_lab.tune.results import SweepResults, TrialRow, sweep_epochs

RANGES = {
    "aux.weights.caus": (0.01, 10.0),
    "aux.weights.repeat": (0.01, 10.0),
    "aux.weights.tc": (0.01, 10.0),
    "aux.lam": (1.0, 100.0),
    "norm.aux_ratio": (0.05, 2.0),
}
SEEDS = (0, 1, 2)


@pytest.fixture
def sweep(tmp_path: Path) -> SweepSpec:
    search = {k: {"type": "float", "low": lo, "high": hi, "log": True} for k, (lo, hi) in RANGES.items()}
    data = good_sweep(search=search, seeds=list(SEEDS), base={"aux.losses": ["caus", "repeat", "tc"]})
    return load_sweep(write_sweep(tmp_path, data))


def _hash(*parts: object) -> str:
    return hashlib.sha256(repr(parts).encode()).hexdigest()


def _results(sweep: SweepSpec, n: int = 24) -> SweepResults:
    """n trials: the defaults, completed ones, a pruned and a failed one, two running."""
    rng, epochs = random.Random(0), sweep_epochs(sweep)
    trials, job_epochs = [], {}
    for i in range(n):
        params = {k: math.exp(rng.uniform(math.log(lo), math.log(hi))) for k, (lo, hi) in RANGES.items()}
        state = {n - 1: "RUNNING", n - 2: "RUNNING", 3: "PRUNED", 5: "FAIL"}.get(i, "COMPLETE")
        cells = tuple(Cell("Pendulum-v1", s, _hash(i, s)) for s in SEEDS)
        trained = epochs if state == "COMPLETE" else rng.randrange(1, epochs)
        job_epochs |= {c.job: trained for c in cells}
        reason = {"PRUNED": f"pruned at epoch {trained}", "FAIL": "job 1234 (Pendulum-v1 seed 0) failed"}
        trials.append(
            TrialRow(
                number=i,
                label="defaults" if i == 0 else "",
                state=state,
                value=rng.uniform(-1, 1) if state == "COMPLETE" else None,
                params=params,
                cells=cells,
                intermediate={trained - 1: rng.uniform(-1, 1)} if state in ("RUNNING", "PRUNED") else {},
                reason=reason.get(state),
            )
        )
    baseline = tuple(Cell("Pendulum-v1", s, _hash("base", s)) for s in SEEDS)
    states = {j: "succeeded" for j in job_epochs}
    return SweepResults(sweep, tuple(trials), baseline, {"Pendulum-v1": -150.0}, job_epochs, states, {})


def _render(results: SweepResults, width: int, jobs: bool = False) -> list[str]:
    console = Console(width=width, file=io.StringIO(), record=True)
    console.print(status(results, "store.sqlite", "journal", jobs=jobs))
    return [line.rstrip() for line in console.export_text().splitlines()]


def _row(lines: list[str], t: TrialRow) -> str:
    (row,) = [line for line in lines if line.split(" ", 1)[0] == str(t.number)]
    return row


@pytest.mark.parametrize("width", [80, 120])
def test_each_trial_is_one_line_with_its_params_to_3_digits(sweep: SweepSpec, width: int) -> None:
    results = _results(sweep)
    lines = _render(results, width)
    assert max(len(line) for line in lines) <= width
    header = next(line for line in lines if line.startswith("trial "))
    assert header.split() == ["trial", "state", "value", "caus", "repeat", "tc", "lam", "aux_ratio", "epochs"]
    for t in results.trials:
        cells = _row(lines, t).split()
        first = [str(t.number), *([t.label] if t.label else []), t.state.lower()]
        assert cells[: len(first)] == first
        assert cells[-6:-1] == [f"{t.params[k]:.3g}" for k in RANGES]  # in the search's order
        trained = sum(results.job_epochs[j] for j in t.jobs)
        assert cells[-1] == f"{trained}/{len(t.jobs) * sweep_epochs(sweep)}"
        if t.value is not None:
            assert f"{t.value:.4g}" in cells
        if t.intermediate:
            ((at, v),) = t.intermediate.items()
            assert f"({v:.4g} at {at})" in _row(lines, t)
    text = "\n".join(lines)
    assert not any(j[:8] in text for t in results.trials for j in t.jobs)
    assert "no aux (reference, not a trial): Pendulum-v1 -150; 3 jobs" in text
    assert "job hashes: roboaux tune status x --jobs" in text


def test_jobs_adds_every_hash_of_each_trial_and_of_the_baseline(sweep: SweepSpec) -> None:
    results = _results(sweep, n=6)
    lines = _render(results, 200, jobs=True)
    for t in results.trials:
        assert _row(lines, t).endswith(" ".join(j[:8] for j in t.jobs))
    text = "\n".join(lines)
    assert "jobs " + " ".join(c.job[:8] for c in results.baseline) in text and "--jobs" not in text


def test_reasons_are_lines_below_the_table_and_the_best_keeps_whole_keys(sweep: SweepSpec) -> None:
    results = _results(sweep)
    lines = _render(results, 80)
    why = {t.number: t.reason for t in results.trials if t.reason}
    assert len(why) == 2
    for n, reason in why.items():
        assert f"trial {n}: {reason}" in lines
    best = results.best
    assert best is not None
    text = " ".join(lines)
    assert f"best: trial {best.number}, {best.value:.4g}: aux.weights.caus=" in text


def test_headers_are_the_last_part_of_each_key_unless_two_end_alike(sweep: SweepSpec) -> None:
    results = _results(sweep, n=1)
    assert list(param_headers(results).values()) == ["caus", "repeat", "tc", "lam", "aux_ratio"]
    t = results.trials[0]
    other = TrialRow(1, "", "WAITING", None, {"loss.caus": 2}, (), {}, None)  # a key beyond the search
    both = SweepResults(sweep, (t, other), (), {}, {}, {}, {})
    headers = param_headers(both)
    assert headers["aux.weights.caus"] == "aux.weights.caus" and headers["loss.caus"] == "loss.caus"
    assert headers["aux.lam"] == "lam"
