"""Where a steady epoch's time goes: seconds per epoch and share, phase by phase.

A pack trains at the full config (thesis profile unless the configs say otherwise); one untimed
epoch first (warm-up cycles, calibration, first allocations), then ``epochs`` timed epochs with
checkpoints written to a temporary workdir after each, as the runner does. Timing wrappers are
put around the trainer's methods, its envs and its parts (no timer lives in library code); each
phase counts its own time only (a nested phase's time is taken out of its caller's), so the
phases add up to the epoch. Evaluation (every ``loop.eval_every`` epochs) is measured once after
the timed epochs and divided by ``eval_every``: its share of an epoch, not one epoch's spike.

Phases: env step (training envs' step and reset), acting (normalising the observation, the
actor forward, noise, the per-episode perturbation), replay store (transitions and observation
statistics), rollout loop (the rest of the rollout: episode bookkeeping), batch (replay sampling
and normalisation), noise adapt (parameter-noise adaptation), RL update (critic and actor
steps, target update), aux step, metrics/diagnostics (gradient statistics, per-step sums, the
epoch's metrics, the sink), train loop (the rest of a train cycle), eval env step, eval (ours),
checkpoint, other (the epoch's time no wrapper saw).

    OMP_NUM_THREADS=1 .venv/bin/python bench/phases.py [--envs Humanoid-v5 ...] [--aux none caus ...]
        [--pack 3] [--epochs 1]   # --aux: none or one loss (tc, prop, caus, repeat, predict)

``profile_epoch(cfgs, epochs)`` is what bench/study.py imports: phase -> seconds per steady epoch.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Iterator  # noqa: E402
from contextlib import contextmanager  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import torch  # noqa: E402

from roboaux_lab.agent import diagnostics  # noqa: E402
from roboaux_lab.config import RunConfig, make_config  # noqa: E402
from roboaux_lab.train import loop  # noqa: E402
from roboaux_lab.train.loop import PackTrainer  # noqa: E402
from roboaux_lab.train.metrics import CycleStats  # noqa: E402
from roboaux_lab.train.sink import MemorySink  # noqa: E402

PHASES = (
    "env step", "acting", "replay store", "rollout loop", "batch", "noise adapt", "RL update",
    "aux step", "metrics/diagnostics", "train loop", "eval env step", "eval (ours)", "checkpoint",
    "other",
)  # fmt: skip
ENVS = ("HalfCheetah-v5", "Ant-v5", "Humanoid-v5", "HumanoidStandup-v5")
AUX_SETS: dict[str, list[str]] = {"none": []} | {n: [n] for n in ("tc", "prop", "caus", "repeat", "predict")}
DEFAULT_AUX = ("none", "caus")


class Clock:
    """Exclusive time per phase: a nested phase's time is taken out of the phase around it."""

    def __init__(self, timer: Callable[[], float] = time.perf_counter) -> None:
        self.timer = timer
        self.seconds = dict.fromkeys(PHASES, 0.0)
        self._inner: list[float] = []  # per open phase: the time its nested phases took

    def wrap(self, phase: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        seconds, inner, timer = self.seconds, self._inner, self.timer

        def timed(*args: Any, **kwargs: Any) -> Any:
            inner.append(0.0)
            t0 = timer()
            try:
                return fn(*args, **kwargs)
            finally:
                dt = timer() - t0
                nested = inner.pop()
                seconds[phase] += dt - nested
                if inner:
                    inner[-1] += dt

        return timed

    def reset(self) -> None:
        for k in self.seconds:
            self.seconds[k] = 0.0


def _patch(obj: Any, name: str, clock: Clock, phase: str) -> None:
    if not hasattr(obj, name):
        raise AttributeError(
            f"bench/phases.py: {type(obj).__name__} has no {name!r} any more: update the wrappers"
        )
    setattr(obj, name, clock.wrap(phase, getattr(obj, name)))


@contextmanager
def _module_patches(clock: Clock) -> Iterator[None]:
    """Wrappers on module-level names and classes the trainer looks up (undone afterwards)."""
    saved: list[tuple[Any, str, Any]] = []

    def put(owner: Any, name: str, phase: str) -> None:
        saved.append((owner, name, getattr(owner, name)))
        setattr(owner, name, clock.wrap(phase, getattr(owner, name)))

    batches = loop.CycleBatches
    timed_batches = type("TimedCycleBatches", (batches,), {})
    for name in ("train", "observations"):
        setattr(timed_batches, name, clock.wrap("batch", getattr(batches, name)))
    saved.append((loop, "CycleBatches", batches))
    loop.CycleBatches = timed_batches  # type: ignore[misc]
    put(loop, "epoch_metrics", "metrics/diagnostics")
    put(loop, "save_checkpoints", "checkpoint")
    put(diagnostics, "grad_stats", "metrics/diagnostics")
    put(CycleStats, "add", "metrics/diagnostics")
    try:
        yield
    finally:
        for owner, name, value in reversed(saved):
            setattr(owner, name, value)


def _instrument(t: PackTrainer, clock: Clock) -> None:
    for env in t.envs:
        _patch(env, "step", clock, "env step")
        _patch(env, "reset", clock, "env step")
    for env in t.eval_envs:
        _patch(env, "step", clock, "eval env step")
        _patch(env, "reset", clock, "eval env step")
    _patch(t, "_act", clock, "acting")
    _patch(t.acting, "episode_start", clock, "acting")
    _patch(t, "_rollout", clock, "rollout loop")
    _patch(t.replay, "add_many", clock, "replay store")
    _patch(t.obs_norm, "update_many", clock, "replay store")
    _patch(t, "_train_cycle", clock, "train loop")
    _patch(t.noise, "adapt", clock, "noise adapt")
    a = t.agent
    _patch(a, "update", clock, "RL update")
    _patch(a.main_path, "main", clock, "RL update")
    _patch(a.nets, "soft_update", clock, "RL update")
    # each arm's aux step (its configured path, and autograd for the diagnosed last step), and
    # the shared passes that run several arms' manual aux steps at once (agent._aux)
    for path in {id(p): p for g in a.groups for p in (g.path, g.autograd)}.values():
        _patch(path, "aux", clock, "aux step")
    if hasattr(a, "_aux"):
        _patch(a, "_aux", clock, "aux step")
    _patch(t, "_check_divergence", clock, "metrics/diagnostics")
    _patch(t.sink, "log_epoch", clock, "metrics/diagnostics")
    _patch(t.sink, "log_episodes", clock, "metrics/diagnostics")
    _patch(t, "_evaluate", clock, "eval (ours)")


def profile_epoch(
    cfgs: list[RunConfig], epochs: int, timer: Callable[[], float] = time.perf_counter
) -> dict[str, float]:
    """Phase -> seconds per steady epoch of the pack ``cfgs`` (every phase of PHASES; they add up
    to the epoch, evaluation amortised over ``loop.eval_every``). Runs 1 + ``epochs`` epochs.
    ``timer``: wall time by default; ``time.thread_time`` (CPU time) compares code on a busy machine."""
    if epochs < 1:
        raise ValueError(f"epochs must be >= 1, got {epochs}")
    torch.set_grad_enabled(True)
    with tempfile.TemporaryDirectory(prefix="roboaux-phases-") as tmp:
        workdirs = [Path(tmp) / f"m{s}" for s in range(len(cfgs))]
        for w in workdirs:
            w.mkdir()
        clock = Clock(timer)
        try:
            t = PackTrainer(cfgs, MemorySink(), workdirs)
            _instrument(t, clock)
            with _module_patches(clock):
                t._epoch()  # warm-up cycles, calibration, first allocations: untimed
                clock.reset()
                t0 = timer()
                for _ in range(epochs):
                    t._epoch()
                total = timer() - t0
                out = {k: v / epochs for k, v in clock.seconds.items()}
                out["other"] = total / epochs - sum(out.values())
                every = cfgs[0].loop.eval_every
                if every:  # one evaluation, its share of an epoch
                    clock.reset()
                    t._evaluate(every)
                    for k in ("eval env step", "eval (ours)"):
                        out[k] += clock.seconds[k] / every
        finally:
            torch.set_flush_denormal(False)
    return out


def table(title: str, phases: dict[str, float]) -> str:
    total = sum(phases.values())
    lines = [f"{title}: {total:.2f} s per epoch", f"  {'phase':<20} {'s/epoch':>8} {'%':>6}"]
    lines += [f"  {k:<20} {v:>8.3f} {100 * v / total:>5.1f}%" for k, v in phases.items()]
    return "\n".join(lines)


def side_by_side(title: str, before: list[dict[str, float]], after: list[dict[str, float]]) -> str:
    """Medians over the interleaved runs of each tree, and before / after per phase."""
    b = {k: statistics.median(r[k] for r in before) for k in before[0]}
    a = {k: statistics.median(r[k] for r in after) for k in after[0]}
    tb, ta = sum(b.values()), sum(a.values())
    head = f"{title}: {tb:.2f} -> {ta:.2f} s per epoch (x{tb / ta:.2f}), medians of {len(before)} runs each"
    lines = [head, f"  {'phase':<20} {'before':>8} {'after':>8} {'ratio':>6}"]
    for k in b:
        ratio = f"{b[k] / a[k]:.2f}" if a.get(k, 0) > 1e-4 else "-"
        lines.append(f"  {k:<20} {b[k]:>8.3f} {a.get(k, 0.0):>8.3f} {ratio:>6}")
    return "\n".join(lines)


def _configs(args: argparse.Namespace, env: str, aux: str) -> list[RunConfig]:
    overrides = {"env.id": env, "aux.losses": AUX_SETS[aux], **dict(kv.split("=", 1) for kv in args.set)}
    return [make_config(profile=args.profile, overrides={**overrides, "seed": s}) for s in range(args.pack)]


def _in_tree(tree: Path, args: argparse.Namespace, env: str, aux: str) -> dict[str, float]:
    """One profile in a fresh process importing roboaux_lab from ``tree`` (this script's wrappers)."""
    cmd = [sys.executable, __file__, "--envs", env, "--aux", aux, "--pack", str(args.pack), "--epochs",
           str(args.epochs), "--profile", args.profile, "--clock", args.clock, "--json",
           *(["--set", *args.set] if args.set else [])]  # fmt: skip
    env_vars = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run(cmd, env=env_vars, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise SystemExit(f"profile in {tree} failed:\n{out.stderr[-2000:]}")
    result: dict[str, float] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--envs", nargs="+", default=list(ENVS))
    ap.add_argument("--aux", nargs="+", default=list(DEFAULT_AUX), choices=list(AUX_SETS))
    ap.add_argument("--pack", type=int, default=3)
    ap.add_argument("--epochs", type=int, default=1)
    ap.add_argument("--profile", default="thesis")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="config overrides (strings)")
    ap.add_argument("--clock", choices=["wall", "cpu"], default="wall", help="cpu: this thread's CPU time")
    ap.add_argument("--against", type=Path, metavar="TREE",
                    help="a source tree (git archive of a commit), profiled in turn")  # fmt: skip
    ap.add_argument("--rounds", type=int, default=2, help="with --against: runs per tree, interleaved")
    ap.add_argument("--json", action="store_true", help="print one JSON line of the phases")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    timer = time.thread_time if args.clock == "cpu" else time.perf_counter
    here = Path(__file__).resolve().parents[1]
    for env in args.envs:
        for aux in args.aux:
            title = f"{env}, {aux}, pack of {args.pack} ({args.clock} time)"
            print(title, file=sys.stderr, flush=True)
            if args.against is None:
                phases = profile_epoch(_configs(args, env, aux), args.epochs, timer)
                print(json.dumps(phases) if args.json else table(title, phases), flush=True)
                continue
            before: list[dict[str, float]] = []
            after: list[dict[str, float]] = []
            for r in range(args.rounds):  # interleaved, the order flipped every other round
                pair = [(args.against, before), (here, after)]
                for tree, runs in pair if r % 2 == 0 else pair[::-1]:
                    runs.append(_in_tree(tree, args, env, aux))
            print(side_by_side(f"{title}, {args.against} -> this tree", before, after), flush=True)


if __name__ == "__main__":
    main()
