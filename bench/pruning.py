"""What pruning would have saved on a finished (or running) sweep: its COMPLETE trials' recorded
curves replayed under several pruners, and what each would have cut.

    .venv/bin/python bench/pruning.py SWEEP_OR_JOURNAL [--db URL] [--study NAME]
                                      [--studies-dir studies] [--as-run] [--json PATH]

SWEEP_OR_JOURNAL: a sweep name or file (its Optuna study beside the store ``--db``), or an Optuna
journal file (``db/roboaux.optuna.journal``, or a copy of it; its study is ``--study`` or its only
one, its settings from the sweep file of that name in ``--studies-dir``). Read only.

The stored trials are fed, in the order they completed, to a fresh in-memory study carrying each
rule's REAL pruner class (Optuna's MedianPruner for ``median best``, ours for ``median current``,
both with the sweep's median settings; Optuna's HyperbandPruner; NopPruner): each trial is asked,
reports its curve epoch by epoch and stops at the first epoch the pruner says so
(``trial.should_prune()``), so it is judged only against the trials completed before it in the
replay (a trial the rule pruned ends PRUNED, not COMPLETE, as in a sweep that ran the rule: the
median then leaves it out; Hyperband's rungs count it, as its class does).
Saved time counts epochs (each taken to cost the same): a trial pruned at epoch e trained e of its
epochs. ``--as-run`` replays again on the sweep's own timeline (:func:`replay_as_run`): with
``--workers 2`` a trial's early epochs were judged against fewer completed trials. What no replay
can tell: the sampler would have drawn other trials after a pruning.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import optuna

from roboaux_lab.studies.errors import StudyError
from roboaux_lab.studies.sweep import load_sweep
from roboaux_lab.studies.sweep_search import PRUNERS, Settings
from roboaux_lab.tune.errors import TuneError
from roboaux_lab.tune.space import make_pruner

State = optuna.trial.TrialState


@dataclass
class Outcome:
    rule: str
    pruned: dict[int, int]
    """trial number -> the epoch it was pruned at."""
    epochs: int
    epochs_unpruned: int
    best_survives: bool
    top3_survive: int


def rules(pruner: Settings) -> dict[str, optuna.pruners.BasePruner]:
    """The rules replayed: the sweep's median settings under both compares, Optuna's hyperband
    (and with its first rung at the median's warm-up), none."""
    median = dict(pruner.settings) if pruner.name == "median" else dict(PRUNERS["median"])
    band = dict(pruner.settings) if pruner.name == "hyperband" else dict(PRUNERS["hyperband"])
    warm = max(1, int(median["n_warmup_steps"]))
    knobs = ", ".join(f"{k} {v}" for k, v in median.items() if k != "compare")
    return {
        f"median best (Optuna's; {knobs})": make_pruner(Settings("median", median | {"compare": "best"})),
        "median current (ours; the same)": make_pruner(Settings("median", median | {"compare": "current"})),
        f"hyperband ({', '.join(f'{k} {v}' for k, v in band.items())})": make_pruner(
            Settings("hyperband", band)
        ),
        # no rung before the median's warm-up: epoch 1 of an RL curve is noise
        f"hyperband (min_resource {warm})": make_pruner(Settings("hyperband", band | {"min_resource": warm})),
        "none": make_pruner(Settings("none", {})),
    }


def replay(
    name: str, direction: optuna.study.StudyDirection, trials: list[optuna.trial.FrozenTrial], pruner: Any
) -> dict[int, int]:
    """Stored trial number -> the epoch the pruner stops it at, for those it stops."""
    # the same study name: Hyperband's bracket of a trial is a hash of it and the trial's number
    study = optuna.create_study(study_name=name, direction=direction, pruner=pruner)
    pruned: dict[int, int] = {}
    for stored in trials:
        live = study.ask()
        for epoch in sorted(stored.intermediate_values):
            live.report(stored.intermediate_values[epoch], epoch)
            if live.should_prune():
                pruned[stored.number] = epoch
                study.tell(live, state=State.PRUNED)
                break
        else:
            study.tell(live, stored.value)
    return pruned


def replay_as_run(
    name: str, direction: optuna.study.StudyDirection, trials: list[optuna.trial.FrozenTrial], pruner: Any
) -> dict[int, int]:
    """As :func:`replay`, on the sweep's own timeline: each trial asked at its stored start, its
    epochs spread evenly up to its stored completion, so that an epoch is judged only against the
    trials completed by then (with ``--workers 2``, fewer than in completion order)."""
    study = optuna.create_study(study_name=name, direction=direction, pruner=pruner)
    events: list[tuple[float, int, int, int]] = []  # (time, ask 0 | report 1 | tell 2, trial, epoch)
    for i, t in enumerate(trials):
        assert t.datetime_start is not None and t.datetime_complete is not None
        start, end = t.datetime_start.timestamp(), t.datetime_complete.timestamp()
        last = max(t.intermediate_values)
        events += [(start, 0, i, 0), (end, 2, i, last)]
        events += [(start + (end - start) * e / last, 1, i, e) for e in t.intermediate_values]
    live: dict[int, optuna.Trial] = {}
    pruned: dict[int, int] = {}
    for _, kind, i, epoch in sorted(events):
        stored = trials[i]
        if stored.number in pruned:
            continue
        if kind == 0:
            live[i] = study.ask()
        elif kind == 1:
            live[i].report(stored.intermediate_values[epoch], epoch)
            if live[i].should_prune():
                pruned[stored.number] = epoch
                study.tell(live[i], state=State.PRUNED)
        else:
            study.tell(live[i], stored.value)
    return pruned


def outcome(
    rule: str, trials: list[optuna.trial.FrozenTrial], pruned: dict[int, int], maximize: bool
) -> Outcome:
    full = {t.number: max(t.intermediate_values) for t in trials}  # epochs count from 1
    ranked = sorted(trials, key=lambda t: float(t.value or 0.0), reverse=maximize)
    top = [t.number for t in ranked[:3]]
    return Outcome(
        rule,
        pruned,
        epochs=sum(pruned.get(n, e) for n, e in full.items()),
        epochs_unpruned=sum(full.values()),
        best_survives=top[0] not in pruned,
        top3_survive=sum(n not in pruned for n in top),
    )


def table(outcomes: list[Outcome], best: optuna.trial.FrozenTrial, top: list[int]) -> str:
    rows = [
        f"best trial {best.number} (value {best.value:.3f}); top 3: {', '.join(map(str, top))}",
        "",
        "| rule | pruned (trial@epoch) | epochs run / unpruned | saved | best survives | top 3 survive |",
        "|---|---|---|---|---|---|",
    ]
    for o in outcomes:
        cut = ", ".join(f"{n}@{e}" for n, e in sorted(o.pruned.items())) or "-"
        saved = f"{1.0 - o.epochs / o.epochs_unpruned:.0%}"
        best_ok = "yes" if o.best_survives else "NO"
        cells = [o.rule, cut, f"{o.epochs} / {o.epochs_unpruned}", saved, best_ok, f"{o.top3_survive}/3"]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def open_study(
    target: str, db: str | None, study: str | None, studies_dir: Path
) -> tuple[optuna.Study, Settings]:
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    from roboaux_lab.tune.storage import optuna_storage

    path = Path(target)
    if path.suffix == ".journal":
        if not path.is_file():
            raise SystemExit(f"{target}: no such journal file")
        storage: Any = JournalStorage(JournalFileBackend(str(path)))
        names = optuna.get_all_study_names(storage)
        if study is None and len(names) != 1:
            raise SystemExit(f"{target}: {len(names)} studies ({', '.join(names)}); pick one with --study")
        name = study or names[0]
        if name not in names:
            raise SystemExit(f"{target}: no study {name!r}; valid: {', '.join(names)}")
        sweep = load_sweep(name.split("@")[0], studies_dir)
    else:
        sweep = load_sweep(target, studies_dir)
        storage, name = optuna_storage(db), sweep.store_name
    return optuna.load_study(study_name=name, storage=storage), sweep.pruner


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("target", metavar="SWEEP_OR_JOURNAL")
    ap.add_argument("--db", default=None, help="the run store (for a sweep name; default: ROBOAUX_DB or db/)")
    ap.add_argument("--study", default=None, help="the study in the journal (default: its only one)")
    ap.add_argument("--studies-dir", type=Path, default=Path("studies"))
    ap.add_argument("--as-run", action="store_true", help="also replay on the sweep's own timeline")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        study, pruner = open_study(args.target, args.db, args.study, args.studies_dir)
    except (StudyError, TuneError) as e:
        raise SystemExit(str(e)) from None
    except KeyError:  # Optuna's: no such study in the storage
        raise SystemExit(f"{args.target}: no Optuna study of that sweep beside the store (--db?)") from None
    done = [t for t in study.get_trials(deepcopy=False, states=(State.COMPLETE,)) if t.intermediate_values]
    if not done:
        print(f"{study.study_name}: no complete trial with a curve to replay", file=sys.stderr)
        return 1
    done.sort(key=lambda t: (t.datetime_complete, t.number))
    maximize = study.direction == optuna.study.StudyDirection.MAXIMIZE
    outcomes = [
        outcome(rule, done, replay(study.study_name, study.direction, done, p), maximize)
        for rule, p in rules(pruner).items()
    ]
    ranked = sorted(done, key=lambda t: float(t.value or 0.0), reverse=maximize)
    order = ", ".join(str(t.number) for t in done)
    print(f"{study.study_name}: {len(done)} complete trials replayed in the order they completed ({order})")
    print(table(outcomes, ranked[0], [t.number for t in ranked[:3]]))
    result: dict[str, Any] = {"completed_order": [asdict(o) for o in outcomes]}
    if args.as_run:
        timed = [
            outcome(rule, done, replay_as_run(study.study_name, study.direction, done, p), maximize)
            for rule, p in rules(pruner).items()  # fresh pruners: Hyperband keeps state
        ]
        print("\nOn the sweep's own timeline (each epoch against the trials completed by then):\n")
        print(table(timed, ranked[0], [t.number for t in ranked[:3]]).split("\n", 2)[2])
        result["as_run"] = [asdict(o) for o in timed]
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
