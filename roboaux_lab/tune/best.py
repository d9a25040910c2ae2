"""``tune best --write``: the best trial as a study file that ``study run`` takes as it is.

Arms: the best configuration, the untuned defaults (the sweep's base) and no aux (the sweep's
baseline), on the sweep's envs, budget, profile and base, and any seeds (``--seeds 0-9`` to check
the winner on more seeds than it was chosen on). Values are written at full precision, so the
study's jobs at the sweep's seeds are the trials' own jobs (one config hash): only new seeds run.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from roboaux_lab.studies.expand import expand
from roboaux_lab.studies.spec import Arm, load_study
from roboaux_lab.studies.sweep import SweepSpec
from roboaux_lab.tune.errors import TuneError
from roboaux_lab.tune.results import SweepResults, TrialRow


def best_arms(sweep: SweepSpec, best: TrialRow) -> list[Arm]:
    """best, defaults and no aux; "defaults" is left out when the best trial is the defaults."""
    arms = [
        Arm(f"best (trial {best.number})", sweep.overrides(best.params)),
        Arm("defaults", {}),
        sweep.baseline,
    ]
    first = {a.label: expand(sweep.study([a]))[0].hash for a in arms}
    if first[arms[0].label] == first["defaults"]:
        arms = [Arm(f"best = defaults (trial {best.number})", {}), sweep.baseline]
    return arms


def study_text(sweep: SweepSpec, results: SweepResults, name: str, seeds: Sequence[int] | None = None) -> str:
    best = results.best
    if best is None:
        raise TuneError(f"sweep {sweep.store_name!r} has no completed trial yet: nothing to write")
    assert best.value is not None
    head = {
        "name": name,
        "description": (
            f"Best of sweep {sweep.store_name} (trial {best.number}, objective {best.value:.4g}) "
            "vs the untuned defaults and no aux"
        ),
        "envs": list(sweep.envs),
        "seeds": list(seeds if seeds is not None else sweep.seeds),
        "budget": sweep.budget,
        "profile": sweep.profile,
    }
    lines = [
        f"# Written by `roboaux tune best {sweep.name}` from {sweep.source}; run it with `roboaux study run`."
    ]
    lines += [f"{k} = {toml(v)}" for k, v in head.items()]
    if sweep.base:
        lines += ["", "[base]", *(f"{json.dumps(k)} = {toml(v)}" for k, v in sweep.base.items())]
    for arm in best_arms(sweep, best):
        lines += ["", "[[arms]]", f"label = {toml(arm.label)}", f"overrides = {toml(dict(arm.overrides))}"]
    return "\n".join(lines) + "\n"


def write_best(
    sweep: SweepSpec, results: SweepResults, path: Path, seeds: Sequence[int] | None = None
) -> Path:
    """Write the study file and load it back (the same checks as any study file); a file that
    does not load is removed and the error raised."""
    text = study_text(sweep, results, path.stem, seeds)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    try:
        load_study(path)
    except Exception:
        path.unlink()
        raise
    return path


def toml(v: Any) -> str:
    """A TOML value: strings and keys as JSON strings, floats at full precision, inline tables."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise TuneError(f"cannot write the non-finite value {v} to a study file")
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return (
            "{ " + ", ".join(f"{json.dumps(str(k))} = {toml(x)}" for k, x in v.items()) + " }" if v else "{}"
        )
    raise TuneError(f"cannot write {v!r} to a study file")
