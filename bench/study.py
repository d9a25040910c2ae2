"""The whole study's wall time as the benchmark: every distinct pack measured, the study projected.

    OMP_NUM_THREADS=1 .venv/bin/python bench/study.py STUDY [--epochs 3] [--workers 2]
        [--packing mixed|seed|both] [--profile thesis] [--env ENV ...] [--json PATH] [--quick]

The study (a name in studies/ or a path) is expanded at the full budget. Two packings of its jobs,
measured in the same run: the packs the runner forms (``studies.packs.plan_packs`` with the
runner's memory-bounded sizes, mixed across arms, costliest first) and today's seed-only packs
(one arm's seeds, as many as fit, in study order). Every distinct pack (the same member configs
up to seeds) is trained once, in a fresh process (bench/study_probe.py) as a runner worker is,
``--workers`` of them at once on one thread each: start-up, epoch 1 (warm-up and first
allocations), steady epochs (>= 2), one checkpoint write, one evaluation pass. A pack's full time
is start-up + epoch 1 + (epochs - 1) x steady + evaluations + checkpoints; the packs are scheduled
greedily in claim order over the workers (``studies.cost.schedule``) and the makespan is the
projection. Also printed: the phases per env (bench/phases.py, else the probe's coarse ones), raw
env.step rates and the physics floor. The last line is the projection of the runner's packing.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import itertools  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import signal  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402
from types import FrameType  # noqa: E402
from typing import Any  # noqa: E402

from roboaux_lab.runner import memory  # noqa: E402
from roboaux_lab.studies import JobSpec, StudyError, expand, load_study, with_overrides  # noqa: E402
from roboaux_lab.studies.cost import PackTiming, evaluations, schedule  # noqa: E402
from roboaux_lab.studies.packs import plan_packs  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import study_report  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PROBE = Path(__file__).with_name("study_probe.py")
RUNNER, SEED = "runner", "seed-only"


@dataclass
class Task:
    """One probe process: what it measures, and what came back."""

    kind: str  # pack | raw | phases
    payload: dict[str, Any]
    label: str
    result: dict[str, Any] = field(default_factory=dict)
    wall_s: float = 0.0


# --- packings -------------------------------------------------------------------------------


def arm_key(job: JobSpec) -> str:
    """The config up to its seed: what today's packs share."""
    return job.config.without_seed().config_hash()


def seed_packs(jobs: Sequence[JobSpec], workers: int) -> list[list[JobSpec]]:
    """Today's packs: one arm's seeds, in study order, as many as fit (runner/memory.py's rule)."""
    by_arm: dict[str, list[JobSpec]] = {}
    for j in jobs:
        by_arm.setdefault(arm_key(j), []).append(j)
    budget = memory.total_ram() / workers * memory.RAM_SHARE
    fits = int(budget // max(memory.member_bytes(j.config, *memory.env_dims(j.env)) for j in jobs))
    size = max(1, min(max(len(v) for v in by_arm.values()), fits))
    return [v[i : i + size] for v in by_arm.values() for i in range(0, len(v), size)]


def runner_packs(jobs: Sequence[JobSpec], workers: int) -> list[list[JobSpec]]:
    """The packs the runner's claims form on a fresh store, in claim order (``study run``'s sizes)."""
    return plan_packs(jobs, memory.pack_sizes(jobs, workers))


def composition(pack: Sequence[JobSpec]) -> tuple[str, ...]:
    """Packs with equal compositions (the same member configs up to seeds) are measured once."""
    return tuple(sorted(arm_key(j) for j in pack))


# --- running the probes -----------------------------------------------------------------------


def run_tasks(tasks: list[Task], workers: int, tmp: Path) -> None:
    """Each task in its own process, ``workers`` at once, in list order; results in place."""
    pending = list(enumerate(tasks))
    running: dict[int, tuple[subprocess.Popen[bytes], float]] = {}
    try:
        _run(tasks, pending, running, workers, tmp)
    finally:  # Ctrl-C or SIGTERM: no probe outlives the run
        for proc, _ in running.values():
            proc.terminate()
        for proc, _ in running.values():
            proc.wait()


def _run(
    tasks: list[Task],
    pending: list[tuple[int, Task]],
    running: dict[int, tuple[subprocess.Popen[bytes], float]],
    workers: int,
    tmp: Path,
) -> None:
    t_start = time.perf_counter()
    done = 0
    while pending or running:
        while pending and len(running) < workers:
            i, task = pending.pop(0)
            (tmp / f"task{i}.json").write_text(
                json.dumps({**task.payload, "kind": task.kind, "t_launch": time.time()})
            )
            with (tmp / f"task{i}.log").open("wb") as fh:
                proc = subprocess.Popen(
                    [sys.executable, str(PROBE), str(tmp / f"task{i}.json"), str(tmp / f"result{i}.json")],
                    stdout=fh,
                    stderr=subprocess.STDOUT,
                    cwd=ROOT,
                )
            running[i] = (proc, time.perf_counter())
        time.sleep(0.1)
        for i, (proc, t0) in list(running.items()):
            if proc.poll() is None:
                continue
            del running[i]
            task, done = tasks[i], done + 1
            task.wall_s = time.perf_counter() - t0
            out = tmp / f"result{i}.json"
            task.result = (
                json.loads(out.read_text())
                if out.exists()
                else {"error": f"probe exited {proc.returncode} without a result"}
            )
            if "error" in task.result:  # the traceback's last lines: the temp dir goes at the end
                tail = (tmp / f"task{i}.log").read_text(errors="replace").strip().splitlines()[-4:]
                task.result["log_tail"] = tail
                log("\n".join(f"    {line}" for line in tail))
            status = task.result.get("error") or f"{task.wall_s:.0f} s"
            log(f"[{time.perf_counter() - t_start:6.0f} s] {done}/{len(tasks)} {task.label}: {status}")


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# --- the projection ----------------------------------------------------------------------------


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


# --- the run ----------------------------------------------------------------------------------


def build_tasks(
    packings: dict[str, list[list[JobSpec]]], envs: Sequence[str], a: argparse.Namespace, tmp: Path
) -> tuple[list[Task], dict[tuple[str, ...], Task]]:
    """Raw env rates first, then the distinct packs of both packings interleaved, then phases."""
    base = {"epochs": a.epochs, "tmp": str(tmp), "cycles": a.cycles, "eval_episodes": a.eval_episodes}
    tasks = [Task("raw", {"env": e, "steps": a.raw_steps}, f"raw {e}") for e in envs]
    distinct: dict[tuple[str, ...], Task] = {}
    lists: list[list[Task]] = []
    for name, packs in packings.items():
        mine = []
        for p in packs:
            key = composition(p)
            if key not in distinct:
                cfgs = [j.config.canonical_json() for j in p]
                distinct[key] = Task(
                    "pack", {**base, "configs": cfgs}, f"{name} {p[0].env} {study_report.describe(p)}"
                )
                mine.append(distinct[key])
        lists.append(mine)
    for row in itertools.zip_longest(*lists):  # interleaved: drift hits both packings alike
        tasks += [t for t in row if t is not None]
    if a.phases:
        first = packings[next(iter(packings))]
        for e in envs[: 1 if a.quick else None]:
            p = next(p for p in first if p[0].env == e)
            cfgs = [j.config.canonical_json() for j in p]
            # phases.py runs 1 untimed epoch, then the timed ones; its evaluation at full episodes
            timed = {"epochs": a.epochs - 1, "cycles": a.cycles, "configs": cfgs, "env": e}
            tasks.append(Task("phases", timed, f"phases {e} {study_report.describe(p)}"))
    return tasks, distinct


def _interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("study", help="a study name (studies/NAME.toml) or a path to a study file")
    p.add_argument("--epochs", type=int, default=3, help="epochs trained per distinct pack (>= 2; default 3)")
    p.add_argument(
        "--workers", type=int, default=2, help="probe processes at once, and the projection's workers"
    )
    p.add_argument("--packing", choices=("mixed", "seed", "both"), default="both")
    p.add_argument("--profile", default="thesis")
    p.add_argument("--env", action="append", help="only these envs (repeatable)")
    p.add_argument("--no-phases", dest="phases", action="store_false", help="skip the phase profiles")
    p.add_argument("--json", type=Path, metavar="PATH", help="also write the results as JSON")
    p.add_argument("--tmp", type=Path, help="where checkpoints and probe files go (default: a temp dir)")
    p.add_argument(
        "--quick",
        action="store_true",
        help="check the script works: 2 epochs of 6 cycles, 1 eval episode; numbers NOT for reporting",
    )
    a = p.parse_args(argv)
    if a.epochs < 2 or a.workers < 1:
        p.error("--epochs must be >= 2 and --workers >= 1")
    # One eval episode per member is measured; pack_time scales it to the config's episodes.
    a.cycles, a.eval_episodes, a.raw_steps = None, 1, 10_000
    if a.quick:  # and only the study's first two envs unless --env says otherwise
        a.epochs, a.cycles, a.raw_steps = 2, 6, 2_000
    try:
        spec = with_overrides(
            load_study(a.study, ROOT / "studies"), budget="full", profile=a.profile, envs=a.env
        )
    except StudyError as e:
        p.error(str(e))
    if a.quick and not a.env:
        spec = with_overrides(spec, envs=spec.envs[:2])
    jobs = expand(spec)
    packings: dict[str, list[list[JobSpec]]] = {}
    notes: list[str] = []
    if a.packing in ("mixed", "both"):
        packings[RUNNER] = runner_packs(jobs, a.workers)
    if a.packing in ("seed", "both"):
        packings[SEED] = seed_packs(jobs, a.workers)
    signal.signal(signal.SIGTERM, _interrupt)
    tmp = Path(tempfile.mkdtemp(prefix="study-bench-", dir=a.tmp))
    meta: dict[str, Any] = {"loadavg_start": os.getloadavg(), "started": time.strftime("%Y-%m-%d %H:%M:%S")}
    t0 = time.perf_counter()
    try:
        tasks, distinct = build_tasks(packings, spec.envs, a, tmp)
        log(
            f"{spec.name}: {len(jobs)} jobs; {len(tasks)} probes ({len(distinct)} distinct packs) "
            f"on {a.workers} processes"
        )
        run_tasks(tasks, a.workers, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    meta.update(loadavg_end=os.getloadavg(), wall_s=time.perf_counter() - t0)
    out = summarise(spec.name, jobs, packings, tasks, distinct, a, meta, notes)
    study_report.report(out)
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(out, indent=2, default=str) + "\n")
    print(out["last_line"])
    return 0 if out["projection_h"] is not None else 1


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
            "seconds": schedule(durations, a.workers) if ok else None,
            # the same packs claimed costliest first (what the runner's plan does to its own)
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


if __name__ == "__main__":
    raise SystemExit(main())
