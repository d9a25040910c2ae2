"""One measurement of bench/study.py, in a fresh process as the runner's workers are: a pack, a raw
env rate, or a phase profile.

    .venv/bin/python bench/study_probe.py TASK.json RESULT.json

TASK.json: ``{"kind": "pack" | "raw" | "phases", "t_launch": time.time() of the parent when it
started this process, ...}``; see :func:`main`. The result is JSON; a failure writes
``{"error": "<one line>"}`` and exits 1. Start-up is timed from ``t_launch`` (interpreter start,
imports, env and model construction), as a spawned worker pays it before its first epoch.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import json  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)
try:
    torch.set_num_interop_threads(1)
except RuntimeError:
    pass

# What a runner worker imports before it trains (the store, the pack runner): part of start-up.
import roboaux_lab.runner.pack  # noqa: E402, F401
from roboaux_lab.agent.envs import make_env  # noqa: E402
from roboaux_lab.config import RunConfig, from_dict  # noqa: E402
from roboaux_lab.train.loop import PackTrainer  # noqa: E402
from roboaux_lab.train.resume import save_checkpoints  # noqa: E402
from roboaux_lab.train.sink import MemorySink  # noqa: E402


def configs(task: dict[str, Any]) -> list[RunConfig]:
    """The task's member configs; ``cycles`` (``--quick``) shortens every epoch and
    ``eval_episodes`` the evaluation pass (study.py scales it per eval env step), nothing else."""
    cfgs = [from_dict(json.loads(c)) for c in task["configs"]]
    for name in ("cycles", "eval_episodes"):
        if task.get(name):
            cfgs = [replace(c, loop=replace(c.loop, **{name: int(task[name])})) for c in cfgs]
    return cfgs


class Clock:
    """Seconds spent inside wrapped callables, by phase."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    def wrap(self, name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - t0

        return timed


def measure_pack(task: dict[str, Any]) -> dict[str, Any]:
    """Epoch times (the first and the steady ones), one checkpoint write, one evaluation pass.

    The configs keep their full ``loop.epochs``: the trainer only runs the epochs called here, and
    no evaluation falls inside them (the first is at epoch ``eval_every``), so it is timed alone.
    """
    cfgs = configs(task)
    trainer = PackTrainer(cfgs, MemorySink())
    startup = time.time() - float(task["t_launch"])
    startup_cpu = time.process_time()  # this process's CPU since it started
    clock = Clock()  # coarse phases of the steady epochs: physics, the rest of the rollout, updates
    env_step = clock.wrap("env step", lambda env, a: env.__class__.step(env, a))
    for env in trainer.envs:
        env.step = lambda a, env=env: env_step(env, a)  # type: ignore[method-assign]
    rollout = clock.wrap("rollout", trainer._rollout)
    train = clock.wrap("update", trainer._train_cycle)
    epochs: list[float] = []
    epochs_cpu: list[float] = []
    phases: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="study-ckpt-", dir=task.get("tmp")) as tmp:
        dirs = [Path(tmp) / f"m{i}" for i in range(len(cfgs))]
        n = int(task["epochs"])
        for e in range(n):
            if e == 1:  # from epoch 2 on: steady, phases counted
                trainer._rollout, trainer._train_cycle = rollout, train  # type: ignore[method-assign]
                clock.seconds.clear()
            t0, c0 = time.perf_counter(), time.process_time()
            trainer._epoch()
            epochs.append(time.perf_counter() - t0)
            epochs_cpu.append(time.process_time() - c0)
            if e == n - 2:  # untimed: the first write holds every row so far; later ones one epoch's
                save_checkpoints(trainer, dirs, trainer.epoch)
        t0, c0 = time.perf_counter(), time.process_time()
        save_checkpoints(trainer, dirs, trainer.epoch)
        ckpt_s, ckpt_cpu = time.perf_counter() - t0, time.process_time() - c0
    steady = epochs[1:]
    if steady:
        phases = {k: v / len(steady) for k, v in clock.seconds.items()}
        phases["rollout"] -= phases.get("env step", 0.0)
        phases["acting and storing"] = phases.pop("rollout")
        phases["metrics and the rest"] = statistics.mean(steady) - sum(phases.values())
    lp = cfgs[0].loop
    t0, c0 = time.perf_counter(), time.process_time()
    evals = trainer._evaluate(lp.eval_every) if lp.eval_every else {}
    eval_s, eval_cpu = time.perf_counter() - t0, time.process_time() - c0
    torch.set_flush_denormal(False)
    env = trainer.envs[0]
    return {
        "members": len(cfgs),
        "startup_s": startup,
        "epoch_s": epochs,
        "checkpoint_s": ckpt_s,
        "eval_s": eval_s,
        # the same on this process's CPU clock: below the wall times where other work took the core
        "cpu": {
            "startup_s": startup_cpu,
            "epoch_s": epochs_cpu,
            "checkpoint_s": ckpt_cpu,
            "eval_s": eval_cpu,
        },
        "eval_steps": int(sum(sum(lens) for _, lens in evals.values())),
        "eval_episodes": int(sum(len(lens) for _, lens in evals.values())),
        "max_episode_steps": int(getattr(env.spec, "max_episode_steps", None) or 1000),
        "steady_phases_s": phases,
        "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
    }


def raw_rate(task: dict[str, Any]) -> dict[str, Any]:
    """env.step/s with pre-drawn uniform random actions on one thread, resets included."""
    env = make_env(task["env"])
    env.reset(seed=0)
    env.action_space.seed(0)
    steps = int(task["steps"])
    actions = np.stack([env.action_space.sample() for _ in range(steps)])
    resets = 0
    t0, c0 = time.perf_counter(), time.process_time()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
            resets += 1
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    env.close()
    return {
        "env": task["env"],
        "steps": steps,
        "seconds": seconds,
        "rate": steps / seconds,
        "cpu_rate": steps / cpu,
        "resets": resets,
    }


def phases(task: dict[str, Any]) -> dict[str, Any]:
    """bench/phases.py's profile of one pack (phase -> seconds per steady epoch)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from phases import profile_epoch  # type: ignore[import-not-found]

    return {"phases": dict(profile_epoch(configs(task), int(task["epochs"])))}


KINDS: dict[str, Callable[[dict[str, Any]], dict[str, Any]]] = {
    "pack": measure_pack,
    "raw": raw_rate,
    "phases": phases,
}


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: study_probe.py TASK.json RESULT.json", file=sys.stderr)
        return 2
    task_path, out_path = (Path(a) for a in argv)
    try:
        task = json.loads(task_path.read_text())
        out = KINDS[task["kind"]](task)
        rc = 0
    except Exception as e:
        traceback.print_exc()
        out, rc = {"error": f"{type(e).__name__}: {e}".splitlines()[0]}, 1
    out_path.write_text(json.dumps(out))
    return rc


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
