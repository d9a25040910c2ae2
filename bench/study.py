"""The whole study's wall time as the benchmark: every distinct pack measured, the study projected.

    OMP_NUM_THREADS=1 .venv/bin/python bench/study.py STUDY [--epochs 3] [--workers 2]
        [--packing mixed|seed|both] [--profile thesis] [--set KEY=VALUE ...] [--env ENV ...]
        [--json PATH] [--quick]

The study (a name in studies/ or a path) is expanded at the full budget. Two packings of its jobs,
measured in the same run: the packs the runner forms (``studies.packs.plan_packs`` with the
runner's memory-bounded sizes, mixed across arms, in its claim order) and today's seed-only packs
(one arm's seeds, as many as fit, in study order). Every distinct pack (the same member configs
up to seeds) is trained once, in a fresh process (bench/study_probe.py) as a runner worker is,
``--workers`` of them at once on one thread each: start-up, epoch 1 (warm-up and first
allocations), steady epochs (>= 2), one checkpoint write, one evaluation pass. A pack's full time
is start-up + epoch 1 + (epochs - 1) x steady + evaluations + checkpoints; the packs are scheduled
greedily in claim order over the workers (``studies.cost.schedule``) and the makespan is the
projection. Also printed: the phases per env (bench/phases.py, else the probe's coarse ones), raw
env.step rates and the physics floor. The last line is the projection of the runner's packing.
``--set KEY=VALUE`` sets config keys on the study's base, as ``study run --set`` does (e.g.
``--set net.matmul=bf16`` projects the study with bf16 products).
The numbers are made in bench/study_projection.py, printed by bench/study_report.py.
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
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from pathlib import Path  # noqa: E402
from types import FrameType  # noqa: E402
from typing import Any  # noqa: E402

from roboaux_lab.runner import memory  # noqa: E402
from roboaux_lab.studies import JobSpec, StudyError, expand, load_study, with_overrides  # noqa: E402
from roboaux_lab.studies.packs import plan_packs  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import study_report  # noqa: E402
from study_projection import RUNNER, SEED, Task, arm_key, composition, summarise  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PROBE = Path(__file__).with_name("study_probe.py")


# --- packings -------------------------------------------------------------------------------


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
    return plan_packs(jobs, memory.pack_sizes(jobs, workers), workers)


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
            # the env's first pack in study order, not claim order: the profile stays the same
            # pack when the claim order changes, so runs compare
            p = min((p for p in first if p[0].env == e), key=lambda p: min(j.position for j in p))
            cfgs = [j.config.canonical_json() for j in p]
            # phases.py runs 1 untimed epoch, then the timed ones; its evaluation at full episodes
            timed = {"epochs": a.epochs - 1, "cycles": a.cycles, "configs": cfgs, "env": e}
            tasks.append(Task("phases", timed, f"phases {e} {study_report.describe(p)}"))
    return tasks, distinct


def parse_sets(items: Sequence[str]) -> dict[str, Any]:
    """``KEY=VALUE`` pairs; a VALUE that parses as JSON is that (``32``, ``true``), else a string."""
    out: dict[str, Any] = {}
    for item in items:
        key, eq, text = item.partition("=")
        if not eq or not key:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE")
        try:
            out[key] = json.loads(text)
        except json.JSONDecodeError:
            out[key] = text
    return out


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
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a config key on the study's base (repeatable; VALUE as JSON, else a string)",
    )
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
            load_study(a.study, ROOT / "studies"),
            budget="full",
            profile=a.profile,
            envs=a.env,
            sets=parse_sets(a.sets),
        )
    except (StudyError, ValueError) as e:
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


if __name__ == "__main__":
    raise SystemExit(main())
