"""One mixed pack of figure 5's arms vs the seed-only packs of today, run one after another.

HalfCheetah-v5, the thesis profile at real sizes (width 64, batch 64, replay 1e6), 6 arms (no aux,
tc, prop, caus, repeat, predict) x 3 seeds = 18 members: one mixed pack of 18 against 6 packs of
3 seeds (one per arm), each trained in turn. An epoch here is ``--cycles`` cycles of the thesis
schedule (100 env steps per member, then 50 train steps), evaluation off (it costs the same per
member either way). Only steady state is timed: every trainer runs one untimed epoch first (the
warm-up cycles, calibration, first allocations), then every further ``trainer._epoch()`` is timed
on its own, in rounds whose order alternates (a shared machine drifts); medians are reported.
The aggregate rate is every member's env steps over the wall time of one epoch of all 18.

Also measured: the manual aux step of a two-owner group on a row view gathers its owners' rows
each step (a reshape copy); its cost beside the whole aux step of that group.

    OMP_NUM_THREADS=1 .venv/bin/python bench/mixed.py [--rounds 3] [--cycles 5]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import torch  # noqa: E402

torch.set_num_threads(1)

from roboaux_lab.agent.gradients.manual import ManualPath  # noqa: E402
from roboaux_lab.config import RunConfig, make_config  # noqa: E402
from roboaux_lab.train.batch import CycleBatches  # noqa: E402
from roboaux_lab.train.loop import PackTrainer  # noqa: E402
from roboaux_lab.train.sink import MemorySink  # noqa: E402

ENV_ID = "HalfCheetah-v5"
ARMS = [(), ("tc",), ("prop",), ("caus",), ("repeat",), ("predict",)]
SEEDS = (0, 1, 2)


def config(losses: tuple[str, ...], seed: int, cycles: int, epochs: int) -> RunConfig:
    return make_config(
        profile="thesis",
        overrides={
            "env.id": ENV_ID, "aux.losses": list(losses), "seed": seed, "loop.epochs": epochs,
            "loop.cycles": cycles, "loop.warmup_cycles": 3, "loop.eval_every": 0,
        },
    )  # fmt: skip


def timed(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def gather_share(trainer: PackTrainer) -> tuple[float, float]:
    """(us per gather, us per aux step) of the first two-owner manual group on a row view."""
    agent = trainer.agent
    group = next(g for g in agent.groups if isinstance(g.path, ManualPath) and g.path.owner_repr is None)
    path = group.path
    assert isinstance(path, ManualPath)
    norm = trainer.obs_norm.normaliser()
    batches = CycleBatches(trainer.cfg, trainer.replay, trainer.rngs, agent.pairs, norm)
    b = batches.train(trainer.cfg.ddpg.batch_size).rows(group.start, group.stop, group.pairs)
    # the measurement's own steps change these members' weights: it runs after the timed rounds
    reps = 200
    t_gather = timed(lambda: [path._owner_views() for _ in range(reps)]) / reps
    t_aux = timed(lambda: [path.aux(b, False) for _ in range(reps)]) / reps
    return t_gather * 1e6, t_aux * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--cycles", type=int, default=5)
    args = ap.parse_args()
    epochs = 1 + args.rounds
    mixed_cfgs = [config(a, s, args.cycles, epochs) for s in SEEDS for a in ARMS]
    packs = {
        "mixed (1 pack of 18)": [PackTrainer(mixed_cfgs, MemorySink())],
        "seed-only (6 packs of 3, in turn)": [
            PackTrainer([config(a, s, args.cycles, epochs) for s in SEEDS], MemorySink()) for a in ARMS
        ],
    }
    for trainers in packs.values():
        for t in trainers:
            t._epoch()  # untimed: warm-up cycles, calibration, first allocations
    times: dict[str, list[float]] = {name: [] for name in packs}
    names = list(packs)
    for r in range(args.rounds):
        for name in names if r % 2 == 0 else names[::-1]:
            times[name].append(sum(timed(t._epoch) for t in packs[name]))
    steps = len(mixed_cfgs) * args.cycles * mixed_cfgs[0].loop.rollout_steps
    updates = args.cycles * mixed_cfgs[0].loop.train_steps
    print(f"{ENV_ID}, thesis profile, width 64, batch 64; an epoch = {args.cycles} cycles: {steps} env "
          f"steps of 18 members, {updates} updates each; {args.rounds} timed rounds")  # fmt: skip
    rate = {}
    for name, ts in times.items():
        med = statistics.median(ts)
        rate[name] = steps / med
        rounds = ", ".join(f"{t:.2f}" for t in ts)
        print(f"  {name:36s} epoch {med:6.2f} s (rounds {rounds})  {rate[name]:7.0f} env steps/s aggregate")
    us_gather, us_aux = gather_share(packs[names[0]][0])
    print(f"  two-owner row view: gather {us_gather:.0f} us per aux step of {us_aux:.0f} us "
          f"({100 * us_gather / us_aux:.1f}%)")  # fmt: skip
    print(f"mixed / seed-only aggregate env steps/s: {rate[names[0]] / rate[names[1]]:.2f}x")


if __name__ == "__main__":
    main()
