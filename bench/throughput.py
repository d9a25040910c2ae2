"""Env steps/s per member, training included: roboaux packs vs Stable-Baselines3 DDPG.

One process, one thread, HalfCheetah-v5, the thesis schedule (an epoch is 20 cycles x
(100 env steps per member, then 50 train steps of batch 64)). Each pack runs on both gradient
paths (``ddpg.backprop`` manual and autograd, see docs/fidelity.md), the manual rows with three aux
sets and the autograd rows with two, and the pack of 3 with all four losses once more on each path
with ``ROBOAUX_KERNELS=torch`` (no fused C kernels). One more row, "none, whole epochs", is the pack
of 1 without aux as the runner trains it: blocks of 10 whole epochs, one of which evaluates (3
episodes), a checkpoint after each into a temporary workdir (the sink is in memory, no store);
only training env steps count. Every configuration is measured
in interleaved rounds (the order is reversed every other round, SB3 is re-measured next to each
pack size) and the median over all timed epochs is reported, because a shared machine drifts.

Only steady state is timed: a roboaux pack runs one untimed epoch first (its five warm-up
cycles, calibration, first allocations), then every further ``trainer._epoch()`` is timed on its
own; SB3 first learns ``learning_starts`` + one epoch's worth of steps untimed, then every
further ``learn(EPOCH_STEPS, reset_num_timesteps=False)`` is timed on its own.

    OMP_NUM_THREADS=1 .venv/bin/python bench/throughput.py [--rounds 3] [--epochs 2] [--json out.json]
    .venv/bin/python bench/throughput.py --quick          # a check that the script works, ~1-2 min
"""

from __future__ import annotations

import os

# One thread everywhere, before numpy / torch load their thread pools.
for _var in (
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)
try:
    torch.set_num_interop_threads(1)
except RuntimeError:  # already set by an earlier parallel op; intra-op threads are what matter
    pass

from roboaux_lab.agent import kernels  # noqa: E402
from roboaux_lab.agent.envs import make_env  # noqa: E402
from roboaux_lab.config import make_config  # noqa: E402
from roboaux_lab.train import loop as loop_module  # noqa: E402
from roboaux_lab.train.loop import PackTrainer  # noqa: E402
from roboaux_lab.train.sink import MemorySink  # noqa: E402

ENV_ID = "HalfCheetah-v5"
PACK_SIZES = (1, 3, 8)
AUX_SETS: dict[str, tuple[str, ...]] = {
    "none": (),
    "caus": ("caus",),
    "all4": ("tc", "prop", "caus", "repeat"),
}
# (ddpg.backprop, the aux sets measured on it); both paths sit side by side in every round
PATHS: dict[str, tuple[str, ...]] = {"manual": ("none", "caus", "all4"), "autograd": ("none", "all4")}
# The same pack measured on the torch ops a machine without a C compiler falls back to.
FALLBACK = (3, "all4", "all4/torch")
# The decision rule: autograd within 15% of manual on this row deletes the manual path.
DECISION = (3, "all4", 0.85)
AUX_LABELS = {"none": "without aux", "caus": "with caus", "all4": "with all four aux losses"}
SB3 = "sb3-ddpg"
WHOLE = "none, whole epochs"  # eval every 10 epochs and a checkpoint per epoch included
WHOLE_TARGET = 1.5  # x SB3 DDPG's env steps/s, per member
TARGETS = (  # (pack size, aux set, minimum ratio vs SB3 DDPG)
    (1, "none", 1.5),
    (3, "all4", 2.0),
    (8, "none", 4.0),
)
# SB3 DDPG set up as close to the thesis as SB3 allows (see SB3_DIFFERENCES).
SB3_KWARGS: dict[str, Any] = {
    "learning_rate": 1e-3,
    "buffer_size": 1_000_000,
    "learning_starts": 500,
    "batch_size": 64,
    "tau": 0.001,
    "gamma": 0.99,
    "train_freq": (100, "step"),
    "gradient_steps": 50,
    "action_noise": None,
    "policy_kwargs": {"net_arch": {"pi": [64, 64], "qf": [64, 64]}},
    "device": "cpu",
    "verbose": 0,
    "seed": 0,
}
SB3_DIFFERENCES = (
    "critic: SB3 concatenates the action with the observation at the input "
    "([s, a] -> 64 -> 64 -> 1); the thesis critic feeds s through its 64-64 representation "
    "and concatenates a after it ([g(s), a] -> 64 -> 1), one hidden layer more than SB3's",
    "learning rate: SB3 has one learning_rate for actor and critic; 1e-3 is used "
    "(thesis: actor 1e-4, critic 1e-3). It changes learning, not the cost of a step",
    "exploration: action_noise=None; SB3 has no adaptive parameter noise, while roboaux perturbs "
    "a copy of the actor per episode and adapts its scale every 50 train steps (extra passes)",
    "SB3 has no LayerNorm, no running observation normalisation, no critic L2 term and no "
    "per-epoch gradient diagnostics; its replay stores float64 observations",
    "SB3 steps its env through Monitor + DummyVecEnv; both use the same env "
    "(roboaux make_env: gymnasium.make without the passive env checker)",
    "warm-up: SB3 takes 500 uniform random steps before training, roboaux 5 cycles (500 steps) "
    "of its perturbed policy; neither is timed",
)


# --- measurements -----------------------------------------------------------------------------


@dataclass
class Sample:
    """One timed epoch: env steps per member and the wall time they took, training included."""

    steps_per_member: int
    seconds: float
    logged_rate: float | None = None  # the trainer's own perf/env_steps_per_s (roboaux only)
    eval_seconds: float = 0.0  # whole-epoch rows: of ``seconds``, evaluation and checkpoints
    checkpoint_seconds: float = 0.0

    @property
    def rate(self) -> float:
        return self.steps_per_member / self.seconds


@dataclass
class Config:
    name: str  # "<backprop> <aux set>[/torch]", or SB3
    members: int
    aux: tuple[str, ...] | None  # None: SB3
    samples: list[Sample] = field(default_factory=list)

    def median(self) -> float:
        return statistics.median(s.rate for s in self.samples)


class RoboauxBench:
    def __init__(
        self,
        members: int,
        aux: tuple[str, ...],
        cycles: int,
        total_epochs: int,
        ops: str = "c",
        backprop: str = "manual",
    ) -> None:
        self.ops = ops  # ROBOAUX_KERNELS while this pack trains: "c" (fused kernels) or "torch"
        overrides = {
            "env.id": ENV_ID,
            "aux.losses": list(aux),
            "loop.epochs": total_epochs,
            "loop.eval_every": 0,
            "loop.cycles": cycles,
            "ddpg.backprop": backprop,
        }
        os.environ[kernels.ENV_SWITCH] = ops  # the agent picks its LN op when it is built
        kernels.reset()
        cfgs = [make_config(budget="full", overrides={**overrides, "seed": s}) for s in range(members)]
        self.sink = MemorySink()
        try:
            self.trainer = PackTrainer(cfgs, self.sink)
        finally:
            os.environ[kernels.ENV_SWITCH] = "c"
            kernels.reset()
        self.lp = cfgs[0].loop
        self.warm = False

    def _timed_epoch(self) -> Sample:
        t0 = time.perf_counter()
        self.trainer._epoch()
        seconds = time.perf_counter() - t0
        logged = self.sink.epochs[-1][2].get("perf/env_steps_per_s")
        return Sample(self.lp.cycles * self.lp.rollout_steps, seconds, logged)

    def measure(self, epochs: int) -> list[Sample]:
        torch.set_grad_enabled(True)
        os.environ[kernels.ENV_SWITCH] = self.ops
        kernels.reset()
        try:
            if not self.warm:
                self._timed_epoch()  # epoch 1: warm-up cycles, calibration, first allocations
                self.warm = True
            return [self._timed_epoch() for _ in range(epochs)]
        finally:
            os.environ[kernels.ENV_SWITCH] = "c"
            kernels.reset()


class SB3Bench:
    def __init__(self, epoch_steps: int) -> None:
        from stable_baselines3 import DDPG

        self.epoch_steps = epoch_steps
        self.model = DDPG("MlpPolicy", make_env(ENV_ID), **SB3_KWARGS)
        self.warm = False

    def measure(self, epochs: int) -> list[Sample]:
        if not self.warm:
            self.model.learn(total_timesteps=SB3_KWARGS["learning_starts"] + self.epoch_steps)
            self.warm = True
        out = []
        for _ in range(epochs):
            t0 = time.perf_counter()
            self.model.learn(total_timesteps=self.epoch_steps, reset_num_timesteps=False)
            out.append(Sample(self.epoch_steps, time.perf_counter() - t0))
        return out


class WholeEpochBench:
    """A pack of 1 without aux as the runner trains it: evaluation at the config's schedule (3
    episodes every 10 epochs) and a checkpoint after every epoch into a temporary workdir. One
    sample is a block of ``eval_every`` consecutive epochs (exactly one of them evaluates), so
    the rate is what a whole run gets; the eval steps are not counted as env steps."""

    def __init__(self, cycles: int, total_epochs: int, tmp: Path) -> None:
        overrides = {"env.id": ENV_ID, "aux.losses": [], "loop.epochs": total_epochs, "loop.cycles": cycles}
        cfg = make_config(budget="full", overrides=overrides)
        self.lp = cfg.loop
        self.block = self.lp.eval_every
        workdir = tmp / "whole-epochs-member0"
        workdir.mkdir(parents=True)
        self.seconds = {"eval": 0.0, "checkpoint": 0.0}
        self.trainer = PackTrainer([cfg], MemorySink(), [workdir])
        self.trainer._evaluate = self._timed("eval", self.trainer._evaluate)  # type: ignore[method-assign]
        self.warm = False

    def _timed(self, key: str, fn: Any) -> Any:
        def timed(*args: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return fn(*args)
            finally:
                self.seconds[key] += time.perf_counter() - t0

        return timed

    def measure(self, epochs: int) -> list[Sample]:
        """One block of ``eval_every`` epochs per call (``epochs`` is the other rows' count)."""
        torch.set_grad_enabled(True)
        save = loop_module.save_checkpoints
        loop_module.save_checkpoints = self._timed("checkpoint", save)
        try:
            if not self.warm:
                self.trainer._epoch()  # epoch 1: warm-up cycles, calibration, first allocations
                self.warm = True
            self.seconds = {"eval": 0.0, "checkpoint": 0.0}
            t0 = time.perf_counter()
            for _ in range(self.block):
                self.trainer._epoch()
            seconds = time.perf_counter() - t0
        finally:
            loop_module.save_checkpoints = save
        steps = self.block * self.lp.cycles * self.lp.rollout_steps
        return [Sample(steps, seconds, None, self.seconds["eval"], self.seconds["checkpoint"])]


def raw_env_rate(steps: int, seed: int = 0) -> float:
    """env.step/s of HalfCheetah with pre-drawn random actions (resets included, but rare)."""
    env = make_env(ENV_ID)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    actions = np.stack([env.action_space.sample() for _ in range(steps)])
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


# --- machine ----------------------------------------------------------------------------------


def cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=5).stdout
        for line in out.splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.SubprocessError):
        pass
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info() -> dict[str, Any]:
    import gymnasium
    import mujoco
    import stable_baselines3

    return {
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "cpu": cpu_model(),
        "processor": platform.processor(),
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "gymnasium": gymnasium.__version__,
        "mujoco": mujoco.__version__,
        "torch_threads": torch.get_num_threads(),
        "loadavg_start": os.getloadavg(),
    }


# --- the run ----------------------------------------------------------------------------------


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def variants(s: int) -> list[tuple[str, str, str]]:
    """(row name, aux set, kernels) of pack size s: every path's aux sets, the fallback row at S=3."""
    out = []
    for backprop, sets in PATHS.items():
        out += [(f"{backprop} {name}", name, "c") for name in sets]
        if s == FALLBACK[0]:
            out.append((f"{backprop} {FALLBACK[2]}", FALLBACK[1], "torch"))
    return out


def run(
    rounds: int, epochs: int, cycles: int, raw_steps: int, tmp: Path, sizes: tuple[int, ...] = PACK_SIZES
) -> dict[str, Any]:
    total_epochs = 1 + rounds * epochs
    epoch_steps = cycles * make_config(budget="full").loop.rollout_steps
    configs: dict[tuple[int, str], Config] = {}
    benches: dict[tuple[int, str], RoboauxBench | SB3Bench | WholeEpochBench] = {}
    for s in sizes:
        for row, aux, ops in variants(s):
            configs[s, row] = Config(row, s, AUX_SETS[aux])
            benches[s, row] = RoboauxBench(s, AUX_SETS[aux], cycles, total_epochs, ops, row.split()[0])
        if s == 1:  # manual, no aux, as the runner trains it
            configs[1, WHOLE] = Config(WHOLE, 1, ())
            benches[1, WHOLE] = WholeEpochBench(cycles, 2 + rounds * make_config().loop.eval_every, tmp)
    sb3 = Config(SB3, 1, None)
    sb3_bench = SB3Bench(epoch_steps)
    raw: list[float] = []
    # One round: raw env rate, then per pack size SB3 followed by that size's rows on both paths
    # (S = 1: the whole-epoch row first, beside SB3).
    plan: list[tuple[int, str] | None] = []
    for s in sizes:
        plan.append(None)
        plan += [(1, WHOLE)] if s == 1 else []
        plan += [(s, row) for row, _, _ in variants(s)]
    t_start = time.perf_counter()
    for r in range(rounds):
        order = plan if r % 2 == 0 else plan[::-1]
        raw.append(raw_env_rate(raw_steps, seed=r))
        log(f"round {r + 1}/{rounds}: raw env.step {raw[-1]:,.0f}/s")
        for key in order:
            bench, cfg = (sb3_bench, sb3) if key is None else (benches[key], configs[key])
            samples = bench.measure(epochs)
            cfg.samples += samples
            rates = ", ".join(f"{x.rate:,.0f}" for x in samples)
            log(
                f"  {cfg.name:>19} S={cfg.members}: {rates} env steps/s per member"
                f"  [{time.perf_counter() - t_start:,.0f}s]"
            )
    return {"configs": configs, "sb3": sb3, "raw": raw, "epoch_steps": epoch_steps}


def summarise(res: dict[str, Any], meta: dict[str, Any], settings: dict[str, Any]) -> dict[str, Any]:
    sb3: Config = res["sb3"]
    base = sb3.median()
    raw = statistics.median(res["raw"])
    rows = [
        {
            "config": SB3,
            "members": 1,
            "per_member": base,
            "aggregate": base,
            "ratio_per_member": 1.0,
            "ratio_aggregate": 1.0,
            "spread": [min(s.rate for s in sb3.samples), max(s.rate for s in sb3.samples)],
            "samples": [s.rate for s in sb3.samples],
        }
    ]
    for (s, name), cfg in res["configs"].items():
        pm = cfg.median()
        rows.append(
            {
                "config": f"roboaux {name}",
                "aux": name,
                "members": s,
                "per_member": pm,
                "aggregate": s * pm,
                "ratio_per_member": pm / base,
                "ratio_aggregate": s * pm / base,
                "spread": [min(x.rate for x in cfg.samples), max(x.rate for x in cfg.samples)],
                "samples": [x.rate for x in cfg.samples],
                "logged_samples": [x.logged_rate for x in cfg.samples],
            }
        )
    targets = []
    for s, name, need in TARGETS:
        if (s, f"manual {name}") not in res["configs"]:  # --sizes left that pack size out
            continue
        pm = res["configs"][s, f"manual {name}"].median()
        bound = raw / s / base
        targets.append(
            {
                "target": f"pack of {s} {AUX_LABELS[name]} >= {need:g}x SB3 DDPG",
                "members": s,
                "aux": name,
                "need": need,
                "ratio_per_member": pm / base,
                "met_per_member": pm / base >= need,
                "ratio_aggregate": s * pm / base,
                "met_aggregate": s * pm / base >= need,
                "per_member_bound": bound,
                "per_member_reachable": bound >= need,
            }
        )
    whole: dict[str, float] = {}
    if (1, WHOLE) in res["configs"]:
        whole = _whole_epochs(res, base, raw, targets)
    med = {key: cfg.median() for key, cfg in res["configs"].items()}
    fs, faux, fname = FALLBACK
    fused_over_torch = {
        bp: med[fs, f"{bp} {faux}"] / med[fs, f"{bp} {fname}"] for bp in PATHS if (fs, f"{bp} {fname}") in med
    }
    ds, daux, bar = DECISION
    decision: dict[str, Any] = {}
    if (ds, f"autograd {daux}") in med:
        ratio = med[ds, f"autograd {daux}"] / med[ds, f"manual {daux}"]
        paths = {  # autograd over manual, per pack size and aux set both paths ran
            f"S={s} {name}": med[s, f"autograd {name}"] / med[s, f"manual {name}"]
            for s in PACK_SIZES
            for name in PATHS["autograd"]
            if (s, f"autograd {name}") in med
        }
        decision = {
            "row": f"S={ds} {daux}",
            "autograd_over_manual": ratio,
            "bar": bar,
            "delete_manual": ratio >= bar,
            "autograd_over_manual_all": paths,
        }
    return {
        "machine": meta,
        "settings": settings,
        "fused_over_torch_ops": fused_over_torch,
        "decision": decision,
        "whole_epochs": whole,
        "sb3_kwargs": {k: str(v) for k, v in SB3_KWARGS.items()},
        "sb3_differences": list(SB3_DIFFERENCES),
        "raw_env_steps_per_s": raw,
        "raw_env_samples": res["raw"],
        "rows": rows,
        "targets": targets,
    }


def _whole_epochs(
    res: dict[str, Any], base: float, raw: float, targets: list[dict[str, Any]]
) -> dict[str, float]:
    """The whole-epoch row's target (appended to ``targets``) and where its time went."""
    w = res["configs"][1, WHOLE]
    targets.append(
        {
            "target": f"pack of 1 without aux, whole epochs (eval, checkpoints) >= {WHOLE_TARGET:g}x SB3",
            "members": 1,
            "aux": "none",
            "need": WHOLE_TARGET,
            "ratio_per_member": w.median() / base,
            "met_per_member": w.median() / base >= WHOLE_TARGET,
            "ratio_aggregate": w.median() / base,
            "met_aggregate": w.median() / base >= WHOLE_TARGET,
            "per_member_bound": raw / base,
            "per_member_reachable": raw / base >= WHOLE_TARGET,
        }
    )
    spent = sum(x.seconds for x in w.samples)
    return {
        "eval_share": sum(x.eval_seconds for x in w.samples) / spent,
        "checkpoint_share": sum(x.checkpoint_seconds for x in w.samples) / spent,
        "over_training_only": w.median() / res["configs"][1, "manual none"].median(),
    }


def report(out: dict[str, Any]) -> None:
    m, st = out["machine"], out["settings"]
    print(f"\nroboaux-lab throughput benchmark  {m['date']}")
    print(f"machine: {m['cpu']} ({m['cores']} cores; {m['platform']})")
    print(
        f"python {m['python']}  torch {m['torch']}  numpy {m['numpy']}  stable-baselines3 "
        f"{m['stable_baselines3']}  gymnasium {m['gymnasium']}  mujoco {m['mujoco']}"
    )
    print(
        f"threads: torch {m['torch_threads']}, OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}; "
        f"load average at start {m['loadavg_start'][0]:.2f}, at end {m['loadavg_end'][0]:.2f}"
    )
    print(
        f"env {ENV_ID}; epoch = {st['cycles']} cycles x (100 env steps per member, then 50 train steps of "
        f"batch 64); {st['rounds']} interleaved round(s) x {st['epochs']} timed epoch(s) after 1 untimed; "
        f"median over timed epochs" + ("   [--quick: NOT for reporting]" if st["quick"] else "")
    )
    print()
    head = (
        f"{'config':<28}{'S':>3}{'steps/s/member':>16}{'aggregate':>11}{'x SB3/member':>14}"
        f"{'x SB3 aggr.':>13}   spread (min-max per member)"
    )
    print(head)
    print("-" * len(head))
    for r in out["rows"]:
        lo, hi = r["spread"]
        print(
            f"{r['config']:<28}{r['members']:>3}{r['per_member']:>16,.0f}{r['aggregate']:>11,.0f}"
            f"{r['ratio_per_member']:>14.2f}{r['ratio_aggregate']:>13.2f}   {lo:,.0f}-{hi:,.0f}"
        )
    raw = out["raw_env_steps_per_s"]
    base = out["rows"][0]["per_member"]
    print(f"\nraw {ENV_ID} env.step (pre-drawn random actions, no policy, no training): {raw:,.0f} steps/s")
    print(
        "per-member upper bound = raw / S (ignoring all training): "
        + ", ".join(f"S={s}: {raw / s:,.0f}/s = {raw / s / base:.2f}x SB3" for s in st["sizes"])
    )
    if out["fused_over_torch_ops"]:
        fs, faux, fname = FALLBACK
        loaded = "loaded" if kernels.library() is not None else "NOT loaded: every row used torch ops"
        ratios = ", ".join(f"{bp} {x:.2f}x" for bp, x in out["fused_over_torch_ops"].items())
        print(
            f"fused C kernels vs the torch ops of a machine without a compiler (S={fs}, {faux}): "
            f"{ratios} (the '{fname}' rows above; kernels {loaded})"
        )
    d = out["decision"]
    if d:
        print(
            "autograd / manual, aggregate: "
            + ", ".join(f"{k} {v:.2f}" for k, v in d["autograd_over_manual_all"].items())
        )
        verdict = "delete the manual path" if d["delete_manual"] else "keep the manual path"
        print(
            f"decision rule (issue 10): autograd / manual on {d['row']} = {d['autograd_over_manual']:.2f}, "
            f"{'>=' if d['delete_manual'] else '<'} {d['bar']:.2f}: {verdict}"
        )
    w = out["whole_epochs"]
    if w:
        print(
            f"whole epochs (S=1, no aux; every 10th evaluates 3 episodes, a checkpoint after each, into a "
            f"temporary workdir; eval steps not counted): evaluation {100 * w['eval_share']:.1f}% and "
            f"checkpoints {100 * w['checkpoint_share']:.1f}% of the time; {w['over_training_only']:.2f}x "
            "the training-only rate of 'manual none' S=1"
        )
    print("\ntargets (ratio per member | aggregate = S x per member):")
    for t in out["targets"]:
        ok = {True: "MET", False: "not met"}
        note = "" if t["per_member_reachable"] else "  (per-member target above the raw-env bound)"
        print(
            f"  {t['target']}: per member {t['ratio_per_member']:.2f}x {ok[t['met_per_member']]}"
            f" | aggregate {t['ratio_aggregate']:.2f}x {ok[t['met_aggregate']]}"
            f"   [per-member bound {t['per_member_bound']:.2f}x]{note}"
        )
    print(
        f"\nnote: every member of a pack steps its own env on the same thread, so a member's rate is at "
        f"most raw/S; for S=8 that is {raw / 8:,.0f} steps/s, {raw / 8 / base:.2f}x SB3, "
        "before any training."
    )
    gaps = [
        abs(x / y - 1)
        for r in out["rows"]
        if "logged_samples" in r
        for x, y in zip(r["logged_samples"], r["samples"], strict=True)
        if x
    ]
    if gaps:
        print(
            f"check: the trainer's own perf/env_steps_per_s is within {100 * max(gaps):.1f}% of the "
            "timed _epoch() rates (it leaves out the end-of-epoch metrics and sink calls)"
        )
    print(
        "\nSB3 DDPG set-up: MlpPolicy net_arch pi=[64, 64] qf=[64, 64], batch 64, buffer 1e6, "
        "learning_starts 500, train_freq (100, 'step'), gradient_steps 50, gamma 0.99, tau 0.001, "
        "learning_rate 1e-3, action_noise None, device cpu, no eval. Differences from the thesis set-up:"
    )
    for d in out["sb3_differences"]:
        print(f"  - {d}")
    print(
        "roboaux: full budget, thesis profile, continuous normaliser, per-epoch diagnostics on (defaults); "
        "eval off (the whole-epochs row: the config's own schedule, with checkpoints)."
    )
    print("Compare only numbers from one run: the machine is shared and drifts by up to 1.4x within an hour.")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=3, help="interleaved rounds (default 3)")
    p.add_argument(
        "--epochs", type=int, default=2, help="timed epochs per configuration and round (default 2)"
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="check the script works: 1 round, 1 timed epoch of 7 cycles, short raw-env run",
    )
    p.add_argument("--json", type=Path, metavar="PATH", help="also write the results as JSON")
    p.add_argument(
        "--sizes", type=int, nargs="+", default=list(PACK_SIZES), choices=PACK_SIZES,
        help="pack sizes to measure (default 1 3 8; the targets and rules of the others are left out)",
    )  # fmt: skip
    a = p.parse_args(argv)
    cycles = make_config(budget="full").loop.cycles
    warmup = make_config(budget="full").loop.warmup_cycles
    raw_steps = 20_000
    if a.quick:
        # An epoch of 7 cycles: epoch 1 still trains for 2 cycles after its 5 warm-up cycles.
        a.rounds, a.epochs, cycles, raw_steps = 1, 1, warmup + 2, 5_000
    if a.rounds < 1 or a.epochs < 1:
        p.error("--rounds and --epochs must be >= 1")
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        p.error("stable-baselines3 is missing: .venv/bin/pip install -e '.[bench]' (or run `make bench`)")
    settings = {
        "rounds": a.rounds,
        "epochs": a.epochs,
        "cycles": cycles,
        "raw_env_steps": raw_steps,
        "quick": a.quick,
        "sizes": sorted(set(a.sizes)),
    }
    meta = machine_info()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="roboaux-bench-") as tmp:
        res = run(a.rounds, a.epochs, cycles, raw_steps, Path(tmp), tuple(settings["sizes"]))
    meta["loadavg_end"] = os.getloadavg()
    meta["wall_s"] = time.perf_counter() - t0
    out = summarise(res, meta, settings)
    report(out)
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(out, indent=2, default=str) + "\n")
        print(f"\nresults written to {a.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
