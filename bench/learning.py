"""Learning parity: roboaux ``--profile sb3`` beside Stable-Baselines3 DDPG configured identically.

HalfCheetah-v5, 100k env steps, 5 seeds each by default. Each run's final return is the mean of
its last 100 training episodes (roboaux: ``rollout/return_history`` of the last epoch; SB3: its
Monitor's ``ep_info_buffer``, 100 deep). The script prints every seed's figure, each side's mean
with a 95% bootstrap CI, and the ratio of the means (target: sb3 profile >= 0.8 x SB3), and the
``thesis`` and ``code`` profiles' figures on the same seeds. Deterministic evaluation returns at
the end (3 episodes, both sides) are printed beside them for information.

Our runs go through the real trainer (``train_pack``, one pack of all seeds per profile); SB3
through its API, one model per seed. A 2-process pool runs them side by side, one thread each.

``--set KEY=VALUE`` adds a variant of every profile with those config keys set, named after the
values (``--profiles thesis --set net.matmul=bf16`` runs ``thesis`` and ``thesis+bf16`` on the same
seeds): its mean with a 95% bootstrap CI beside the profile's, and the ratio of the means with its
CI (the learning-parity check of an option that should learn as the default does).

    .venv/bin/python bench/learning.py [--steps 100000] [--seeds 5] [--json reports/learning.json]
    .venv/bin/python bench/learning.py --steps 5000 --seeds 2     # a check that it works
    .venv/bin/python bench/learning.py --profiles thesis --set net.matmul=bf16 --no-sb3
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import multiprocessing  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor, as_completed  # noqa: E402
from dataclasses import asdict  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from learning_stats import PROFILES, SB3, Run, summarise, variant_name  # noqa: E402

ENV_ID = "HalfCheetah-v5"
TARGET = 0.8  # roboaux sb3 mean >= TARGET x SB3 mean
EVAL_EPISODES = 3
EVAL_SEED_OFFSET = 1_000_003  # as roboaux_lab.train.loop
ROLLOUT, CYCLES, TRAIN_STEPS, WARMUP_CYCLES = 100, 20, 50, 5  # the thesis schedule
# What the sb3 profile sets, in SB3's terms (roboaux_lab/config/profiles.py "sb3").
SB3_KWARGS: dict[str, Any] = {
    "learning_rate": 1e-3,  # actor and critic
    "buffer_size": 1_000_000,
    "learning_starts": ROLLOUT * WARMUP_CYCLES,  # uniform actions for 500 steps, first update after 600
    "batch_size": 64,
    "tau": 0.001,
    "gamma": 0.99,
    "train_freq": (ROLLOUT, "step"),
    "gradient_steps": TRAIN_STEPS,
    "policy_kwargs": {"net_arch": [64, 64]},  # actor and critic, ReLU, no LayerNorm
    "device": "cpu",
    "verbose": 0,
}
ACTION_NOISE_STD = 0.2
REMAINING = (
    "update order: SB3 steps the critic, then computes the actor loss on the updated critic; "
    "roboaux computes both losses on the same parameters and steps them together (baselines)",
    "replay: SB3 may sample the newest transition; roboaux samples all but the newest; SB3 "
    "stores float64 observations, roboaux float32",
    "random streams: the same seeds give different draws (SB3 numpy/torch global RNGs, "
    "roboaux one torch and one numpy generator per member)",
    "SB3 steps its env through Monitor + DummyVecEnv; both use roboaux make_env",
)


def _threads() -> None:
    import torch

    torch.set_num_threads(1)


def schedule(steps: int) -> tuple[int, int]:
    """(epochs, cycles) of the thesis schedule for ``steps`` env steps per member."""
    if steps % ROLLOUT:
        raise SystemExit(f"--steps must be a multiple of {ROLLOUT}")
    per_epoch = CYCLES * ROLLOUT
    if steps % per_epoch == 0:
        return steps // per_epoch, CYCLES
    return 1, steps // ROLLOUT  # a short check: one epoch of steps / 100 cycles


def run_roboaux(
    profile: str, seeds: list[int], steps: int, sets: dict[str, str] | None = None, name: str | None = None
) -> list[Run]:
    """One pack of ``seeds`` under ``profile`` (and the config keys ``sets``) through the real
    trainer; its runs are called ``name`` (default: the profile)."""
    _threads()
    from roboaux_lab.config import make_config
    from roboaux_lab.train.loop import train_pack
    from roboaux_lab.train.sink import MemorySink

    epochs, cycles = schedule(steps)
    if cycles <= WARMUP_CYCLES:
        raise SystemExit(f"--steps must leave train cycles after the {WARMUP_CYCLES * ROLLOUT} warm-up steps")
    overrides = {"env.id": ENV_ID, "loop.cycles": cycles, "loop.eval_every": epochs,
                 "loop.eval_episodes": EVAL_EPISODES, **(sets or {})}  # fmt: skip
    name = name or profile
    cfgs = [make_config(profile=profile, budget="quick", epochs=epochs, overrides={**overrides, "seed": s})
            for s in seeds]  # fmt: skip
    sink = MemorySink()
    t0 = time.perf_counter()
    result = train_pack(cfgs, sink)
    seconds = time.perf_counter() - t0
    last = {mem: m for mem, ep, m in sink.epochs if ep == epochs}
    out = []
    for i, s in enumerate(seeds):
        if result.states[i] != "succeeded" or i not in last:
            out.append(Run(name, s, float("nan"), 0, float("nan"), seconds))
            continue
        m = last[i]
        out.append(Run(name, s, m["rollout/return_history"], int(m["total/episodes"]),
                       m.get("eval/return", float("nan")), seconds))  # fmt: skip
    return out


def run_sb3(seed: int, steps: int) -> list[Run]:
    """One SB3 DDPG model, seeded, with Gaussian action noise 0.2 (clipped to [-1, 1] by SB3)."""
    _threads()
    from stable_baselines3 import DDPG
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.noise import NormalActionNoise

    from roboaux_lab.agent.envs import make_env

    env = make_env(ENV_ID)
    act_dim = env.action_space.shape[0]  # type: ignore[index]
    noise = NormalActionNoise(np.zeros(act_dim), ACTION_NOISE_STD * np.ones(act_dim))
    t0 = time.perf_counter()
    model = DDPG("MlpPolicy", env, action_noise=noise, seed=seed, **SB3_KWARGS)
    model.learn(total_timesteps=steps)
    seconds = time.perf_counter() - t0
    rets = [float(ep["r"]) for ep in model.ep_info_buffer]  # the last 100 episodes (Monitor)
    eval_env = Monitor(make_env(ENV_ID))
    eval_env.reset(seed=seed + EVAL_SEED_OFFSET)
    ev, _ = evaluate_policy(model, eval_env, n_eval_episodes=EVAL_EPISODES, deterministic=True)
    final = float(np.mean(rets)) if rets else float("nan")
    return [Run(SB3, seed, final, len(rets), float(ev), seconds)]


# --- the run ----------------------------------------------------------------------------------


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def report(runs: list[Run], summary: dict[str, Any], seeds: list[int], steps: int) -> None:
    variants = [n for n in summary if "base" in summary[n]]
    names = [*([SB3] if SB3 in summary else []), *[p for p in PROFILES if p in summary], *variants]
    table: dict[str, dict[int, Run]] = {n: {} for n in names}
    for r in runs:
        table[r.name][r.seed] = r
    print(f"\n{ENV_ID}, {steps:,} env steps, seeds {seeds}: mean return of the last 100 training "
          "episodes (deterministic eval at the end, 3 episodes)")  # fmt: skip
    label = {SB3: "SB3 DDPG", **{n: f"roboaux {n}" for n in names if n != SB3}}
    print(f"| run | {' | '.join(f'seed {s}' for s in seeds)} | mean [95% CI] | / SB3 [95% CI] |")
    print("|---" * (len(seeds) + 3) + "|")
    for n in names:
        cells = [f"{table[n][s].final:,.0f} ({table[n][s].eval_return:,.0f})" if s in table[n] else "-"
                 for s in seeds]  # fmt: skip
        sm = summary.get(n, {})
        lo, hi = sm.get("ci95", (float("nan"), float("nan")))
        mean = f"{sm.get('mean', float('nan')):,.0f} [{lo:,.0f}, {hi:,.0f}]"
        ratio = "-"
        if "ratio_to_sb3" in sm and min(sm["mean"], summary[SB3]["mean"]) <= 0:
            ratio = "n/a (a mean <= 0)"
        elif "ratio_to_sb3" in sm:
            rlo, rhi = sm["ratio_ci95"]
            ratio = f"{sm['ratio_to_sb3']:.2f} [{rlo:.2f}, {rhi:.2f}]"
        print(f"| {label[n]} | {' | '.join(cells)} | {mean} | {ratio} |")
    if "sb3" in summary and SB3 in summary:
        mine, ref = summary["sb3"]["mean"], summary[SB3]["mean"]
        verdict = "met" if mine >= TARGET * ref else "NOT met"
        bar = TARGET * ref
        print(f"\ntarget: roboaux sb3 mean >= {TARGET} x SB3 mean: {mine:,.0f} vs {bar:,.0f}: {verdict}")
        if ref <= 0:
            print("(SB3's mean is not positive: the ratios above do not measure how close the two are)")
    for n in variants:
        sm = summary[n]
        if "base" not in sm:
            continue
        base = summary[sm["base"]]
        lo, hi = sm["ratio_to_base_ci95"]
        print(
            f"\n{n} vs {sm['base']}: mean {sm['mean']:,.0f} [{sm['ci95'][0]:,.0f}, {sm['ci95'][1]:,.0f}] vs "
            f"{base['mean']:,.0f} [{base['ci95'][0]:,.0f}, {base['ci95'][1]:,.0f}]; ratio of the means "
            f"{sm['ratio_to_base']:.2f} [{lo:.2f}, {hi:.2f}]; difference {sm['diff_to_base']:,.0f} "
            f"[{sm['diff_to_base_ci95'][0]:,.0f}, {sm['diff_to_base_ci95'][1]:,.0f}]"
            + (
                " (a mean <= 0: the ratio does not measure closeness)"
                if min(sm["mean"], base["mean"]) <= 0
                else ""
            )
        )
    print("\nWhat remains different between the two (same algorithm otherwise):")
    for line in REMAINING:
        print(f"- {line}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=100_000, help="env steps per run (default 100000)")
    ap.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1 on each side (default 5)")
    ap.add_argument("--profiles", default=",".join(PROFILES), help="roboaux profiles (default: all three)")
    ap.add_argument("--workers", type=int, default=2, help="processes side by side (default 2)")
    ap.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE",
                    help="also run each profile with these config keys set, as PROFILE+VALUE")  # fmt: skip
    ap.add_argument("--no-sb3", dest="sb3", action="store_false", help="skip the SB3 runs")
    ap.add_argument("--json", help="also write the runs and summary to this file")
    args = ap.parse_args()
    seeds = list(range(args.seeds))
    profiles = [p for p in args.profiles.split(",") if p]
    if unknown := set(profiles) - set(PROFILES):
        raise SystemExit(f"unknown profiles {sorted(unknown)}; valid: {', '.join(PROFILES)}")
    if bad := [kv for kv in args.set if "=" not in kv]:
        raise SystemExit(f"--set {bad[0]!r}: expected KEY=VALUE")
    sets = dict(kv.split("=", 1) for kv in args.set)
    variants = {variant_name(p, sets): p for p in profiles} if sets else {}
    if sets:  # a bad key or value (or a CPU that cannot run it) fails here, not in a worker
        from roboaux_lab.config import ConfigError, make_config

        try:
            make_config(overrides=sets)
        except ConfigError as e:
            raise SystemExit(str(e)) from None
    schedule(args.steps)
    start = datetime.datetime.now().astimezone().isoformat(timespec="seconds")
    load0 = os.getloadavg()
    # longest first: the packs (all seeds in one process), then SB3's seeds
    tasks: list[tuple[str, Any]] = [("roboaux", (p, {}, p)) for p in profiles]
    tasks += [("roboaux", (p, sets, v)) for v, p in variants.items()]
    tasks += [("sb3", s) for s in seeds] if args.sb3 else []
    runs: list[Run] = []
    t0 = time.perf_counter()
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=args.workers, mp_context=ctx) as pool:
        futs = {
            (pool.submit(run_roboaux, arg[0], seeds, args.steps, arg[1], arg[2]) if kind == "roboaux"
             else pool.submit(run_sb3, arg, args.steps)): (kind, arg)
            for kind, arg in tasks
        }  # fmt: skip
        for fut in as_completed(futs):
            kind, arg = futs[fut]
            got = fut.result()
            runs += got
            finals = ", ".join(f"{r.final:,.0f}" for r in got)
            what = arg[2] if kind == "roboaux" else arg
            log(f"[{time.perf_counter() - t0:7.0f}s] {kind} {what}: {finals} ({got[0].seconds:.0f}s)")
    summary = summarise(runs, variants)
    report(runs, summary, seeds, args.steps)
    if args.json:
        import torch

        try:
            import stable_baselines3

            sb3_version = stable_baselines3.__version__
        except ImportError:  # --no-sb3 on a machine without the [bench] extra
            sb3_version = None

        doc = {
            "env": ENV_ID, "steps": args.steps, "seeds": seeds, "started": start,
            "wall_s": time.perf_counter() - t0, "loadavg_start": load0, "loadavg_end": os.getloadavg(),
            "python": platform.python_version(), "torch": torch.__version__,
            "stable_baselines3": sb3_version, "sb3_kwargs": SB3_KWARGS, "sets": sets,
            "action_noise_std": ACTION_NOISE_STD, "runs": [asdict(r) for r in runs], "summary": summary,
            "remaining_differences": list(REMAINING),
        }  # fmt: skip
        with open(args.json, "w") as f:
            json.dump(doc, f, indent=1, default=str)
        log(f"wrote {args.json}")


if __name__ == "__main__":
    main()
