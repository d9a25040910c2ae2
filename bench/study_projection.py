"""bench/study.py's numbers: the probes' results turned into per-pack times, projections, the floor.

A packing's projection ("seconds") schedules its measured packs in its claim order: for the
runner's packs, ``studies.packs.plan_packs``' order (balanced over the workers at the estimated
costs). "seconds_costliest_first" schedules the same measured packs longest first (LPT), the
reference that order is meant to beat. Torch-free; the printing is in bench/study_report.py.
"""

from __future__ import annotations

import argparse
import statistics
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import study_report

from roboaux_lab.runner import memory
from roboaux_lab.studies import JobSpec
from roboaux_lab.studies.cost import PackTiming, evaluations, schedule

RUNNER, SEED = "runner", "seed-only"


@dataclass
class Task:
    """One probe process: what it measures, and what came back."""

    kind: str  # pack | raw | phases
    payload: dict[str, Any]
    label: str
    result: dict[str, Any] = field(default_factory=dict)
    wall_s: float = 0.0


def arm_key(job: JobSpec) -> str:
    """The config up to its seed: what today's packs share."""
    return job.config.without_seed().config_hash()


def composition(pack: Sequence[JobSpec]) -> tuple[str, ...]:
    """Packs with equal compositions (the same member configs up to seeds) are measured once."""
    return tuple(sorted(arm_key(j) for j in pack))


def pack_time(m: dict[str, Any], pack: Sequence[JobSpec], measured_cycles: int) -> dict[str, float]:
    """A pack's full-run seconds from its measurement, and the parts they are made of.

    Evaluation is scaled to full-length episodes (``max_episode_steps``; a young policy's short
    Humanoid episodes would understate it), per eval env step as measured.
    """
    lp = pack[0].config.loop
    scale = lp.cycles / measured_cycles  # 1 except --quick, whose epochs are short
    steady = statistics.median(m["epoch_s"][1:]) * scale
    first = m["epoch_s"][0] + steady * (1 - 1 / scale) if scale != 1 else m["epoch_s"][0]
    full_steps = len(pack) * lp.eval_episodes * m["max_episode_steps"]
    eval_pass = m["eval_s"] * full_steps / max(m["eval_steps"], 1)
    timing = PackTiming(m["startup_s"], first, steady, eval_pass, m["checkpoint_s"])
    parts = {
        "startup_s": m["startup_s"],
        "first_epoch_s": first,
        "first_extra_s": first - steady,
        "steady_s": steady,
        "eval_pass_s": eval_pass,
        "checkpoint_s": m["checkpoint_s"],
        "evals": evaluations(lp.epochs, lp.eval_every),
        "epochs": lp.epochs,
        "total_s": timing.run_seconds(lp.epochs, lp.eval_every),
    }
    return parts


def pack_bytes(pack: Sequence[JobSpec]) -> int:
    """runner/memory.py's estimate of a worker training this pack, at full replays."""
    return int(memory.pack_bytes([j.config for j in pack], *memory.env_dims(pack[0].env)))


def floor_s(
    jobs: Sequence[JobSpec], rates: dict[str, float], max_steps: dict[str, int], workers: int
) -> float:
    """Env steps of every job (training, and evaluation at full-length episodes) at the raw rates."""
    total = 0.0
    for j in jobs:
        lp = j.config.loop
        steps = j.env_steps + evaluations(lp.epochs, lp.eval_every) * lp.eval_episodes * max_steps.get(
            j.env, 1000
        )
        total += steps / rates[j.env]
    return total / workers


def summarise(
    name: str,
    jobs: list[JobSpec],
    packings: dict[str, list[list[JobSpec]]],
    tasks: list[Task],
    distinct: dict[tuple[str, ...], Task],
    a: argparse.Namespace,
    meta: dict[str, Any],
    notes: list[str],
) -> dict[str, Any]:
    cycles = a.cycles or jobs[0].config.loop.cycles
    raws = [t.result for t in tasks if t.kind == "raw" and "rate" in t.result]
    rates = {r["env"]: r["rate"] for r in raws}
    cpu_rates = {r["env"]: r["cpu_rate"] for r in raws}
    max_steps = {}
    projections: dict[str, Any] = {}
    for pname, packs in packings.items():
        rows, durations, cpu_durations, failed = [], [], [], []
        for pack in packs:
            m = distinct[composition(pack)].result
            if "error" in m:
                failed.append(m["error"])
                continue
            max_steps[pack[0].env] = m["max_episode_steps"]
            parts = pack_time(m, pack, cycles)
            cpu_parts = pack_time({**m, **m["cpu"]}, pack, cycles)
            cpu_total = cpu_parts["total_s"]
            durations.append(parts["total_s"])
            cpu_durations.append(cpu_total)
            rows.append(
                {
                    "env": pack[0].env,
                    "members": len(pack),
                    "arms": study_report.describe(pack),
                    "peak_rss_bytes": m["peak_rss_bytes"],
                    "coarse_phases_s": m["steady_phases_s"],
                    "memory_estimate_bytes": pack_bytes(pack),
                    **parts,
                    "cpu_total_s": cpu_total,
                    "cpu_startup_s": cpu_parts["startup_s"],
                    "cpu_share": sum(m["cpu"]["epoch_s"]) / sum(m["epoch_s"]),
                }
            )
        ok = not failed
        projections[pname] = {
            "packs": rows,
            "errors": sorted(set(failed)),
            "busy_s": sum(durations),
            "seconds": schedule(durations, a.workers) if ok else None,  # in claim order
            # the same measured packs longest first: LPT, the reference for the claim order
            "seconds_costliest_first": schedule(sorted(durations, reverse=True), a.workers) if ok else None,
            "seconds_cpu": schedule(cpu_durations, a.workers) if ok else None,
        }
    phases = {
        t.payload["env"]: {**t.result, "label": t.label.split(" ", 2)[2]} for t in tasks if t.kind == "phases"
    }
    complete = set(rates) >= {j.env for j in jobs}
    floor = floor_s(jobs, rates, max_steps, a.workers) if complete else None
    floor_cpu = floor_s(jobs, cpu_rates, max_steps, a.workers) if complete else None
    shares = sorted(r["cpu_share"] for p in projections.values() for r in p["packs"])
    share = statistics.median(shares) if shares else None
    if share is not None and share < 0.9:
        notes.append(
            f"the probes had a median {share:.2f} of a core while they trained (range {shares[0]:.2f}-"
            f"{shares[-1]:.2f}; 1.0 = a core each): other work loaded the machine, so the wall times "
            "overstate a quiet machine's; the CPU-time projections are closer to it. Re-run when quiet"
        )
    measured = [n for n in (RUNNER, SEED) if projections.get(n, {}).get("seconds") is not None]
    main_name = measured[0] if measured else next(iter(projections))
    if main_name != RUNNER and RUNNER in projections:
        notes.append(
            f"the runner's packs could not be measured ({'; '.join(projections[RUNNER]['errors'])}); "
            "the last line projects seed-only packs"
        )
    for t in tasks:  # a failed pack probe is named in its packing's table
        if t.kind != "pack" and "error" in t.result:
            notes.append(f"{t.label} not measured: {t.result['error']}")
    final = projections.get(main_name, {}).get("seconds")
    hours = None if final is None else final / 3600
    last = f"projected wall time for {name} (full budget, {a.workers} workers): " + (
        "n/a" if hours is None else f"{hours:.1f} h"
    )
    return {
        "study": name,
        "jobs": len(jobs),
        "settings": {k: v for k, v in vars(a).items() if k != "json"},
        "machine": meta,
        "raw_rates": rates,
        "max_episode_steps": max_steps,
        "floor_s": floor,
        "floor_cpu_s": floor_cpu,
        "cpu_rates": cpu_rates,
        "cpu_share": share,
        "projections": projections,
        "phases": phases,
        "notes": notes,
        "main": main_name,
        "projection_h": hours,
        "last_line": last,
        "distinct": len(distinct),
        "probes": [{"label": t.label, "kind": t.kind, "wall_s": t.wall_s, **t.result} for t in tasks],
    }
