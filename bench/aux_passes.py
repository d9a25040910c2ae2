"""ms per update of the study's mixed packs, this tree against another (aux groups sharing passes).

The runner packs figure 5's HalfCheetah jobs (no aux, tc, prop, caus, repeat, predict x 3 seeds)
into one mixed pack of 18, and Ant's (no aux, tc, prop x 3) into one of 9. This times
``PackAgent.update`` on synthetic batches (batch 64, pairs drawn, thesis profile, manual path),
CPU clock, one thread, glibc's heap kept (``bench/heap.py``'s setting, for either tree),
20 untimed updates then ``--updates`` timed, in rounds that alternate the trees (a shared
machine drifts); each tree runs in its own process (``--against``: a tree made
with ``git archive REV | tar -x -C TREE``). Within this tree's process it also alternates blocks
of 10 updates with every group on its own pass and with the shared passes (the same bits), the
steadier comparison on a loaded machine. Medians and minima per pack, and their ratios.

    OMP_NUM_THREADS=1 .venv/bin/python bench/aux_passes.py --against /tmp/before [--rounds 3]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any

PACKS = {
    "HalfCheetah-v5": (17, 6, ["none", "tc", "prop", "caus", "repeat", "predict"]),
    "Ant-v5": (105, 8, ["none", "tc", "prop"]),
}
SEEDS = 3

CHILD = """
import importlib.util, json, os, sys, time
spec = importlib.util.spec_from_file_location("heap", sys.argv[3])  # bench/heap.py, for both trees
heap = importlib.util.module_from_spec(spec)
spec.loader.exec_module(heap)
heap.keep_heap()  # steadier synthetic-batch timings (bench/heap.py)
sys.path.insert(0, sys.argv[1])
import torch
from roboaux_lab.agent.ddpg import PackAgent, TrainBatch
from roboaux_lab.config import make_config
torch.set_num_threads(1)
eid, obs, act, arms, seeds, updates = json.loads(sys.argv[2])
cfgs = [make_config(overrides={"env.id": eid, "aux.losses": [] if a == "none" else [a], "seed": s})
        for a in arms for s in range(seeds)]
n = len(cfgs)
agent = PackAgent(cfgs, obs, act, [torch.Generator().manual_seed(i) for i in range(n)])
g = torch.Generator().manual_seed(0)
r = lambda *s: torch.randn(*s, generator=g)
o = [r(n, 64, obs) for _ in range(4)]
b = TrainBatch(*o, r(n, 64, act).tanh(), r(n, 64, act).tanh(), r(n, 64), r(n, 64), torch.zeros(n, 64),
               torch.rand(n, 64, generator=g) > 0.3, torch.cat(o, 1))
for c in agent.calibrations():
    c.measure(b.rows(c.start, c.stop, True))
for _ in range(20):
    agent.update(b)
if not hasattr(agent, "passes"):  # a tree from before shared passes
    t0 = time.thread_time()
    for _ in range(updates):
        agent.update(b)
    print(json.dumps({"pack": (time.thread_time() - t0) / updates * 1e3}))
    sys.exit()
# in-process: each group's own pass vs shared passes, alternating blocks of 10 updates (the same bits)
modes = {"alone": [([i], None) for i in range(len(agent.groups))], "shared": agent.passes}
got = {m: [] for m in modes}
for i in range(2 * max(updates // 10, 1)):
    m = list(modes)[i % 2]
    agent.passes = modes[m]
    t0 = time.thread_time()
    for _ in range(10):
        agent.update(b)
    got[m].append((time.thread_time() - t0) / 10 * 1e3)
got["pack"] = sum(got["shared"]) / len(got["shared"])
got["passes"] = [len(modes["alone"]), len(modes["shared"])]
print(json.dumps(got))
"""


def one(tree: Path, env: str, updates: int) -> dict[str, Any]:
    obs, act, arms = PACKS[env]
    arg = json.dumps([env, obs, act, arms, SEEDS, updates])
    heap = Path(__file__).with_name("heap.py")
    cmd = [sys.executable, "-c", CHILD, str(tree), arg, str(heap)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", type=Path, help="the other tree (holds roboaux_lab/)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--updates", type=int, default=100)
    a = ap.parse_args()
    if a.against is not None and not (a.against / "roboaux_lab").is_dir():
        sys.exit(f"--against {a.against}: no roboaux_lab/ there")
    here = Path(__file__).resolve().parents[1]
    trees = [("against", a.against), ("this", here)] if a.against is not None else [("this", here)]
    times: dict[tuple[str, str], list[float]] = {}
    for i in range(a.rounds):
        for name, tree in trees if i % 2 == 0 else trees[::-1]:
            for env in PACKS:
                r = one(tree, env, a.updates)
                times.setdefault((env, name), []).append(r["pack"])
                line = f"round {i} {name:7s} {env}: {r['pack']:.2f} ms/update"
                if "alone" in r:  # this tree: the in-process comparison
                    times.setdefault((env, "alone"), []).extend(r["alone"])
                    times.setdefault((env, "shared"), []).extend(r["shared"])
                    line += f" (aux passes {r['passes'][0]} -> {r['passes'][1]})"
                print(line, file=sys.stderr, flush=True)
    for env, (_, _, arms) in PACKS.items():
        size = len(arms) * SEEDS
        pairs = [("alone", "shared", "in-process, each group's own pass vs shared")]
        if a.against is not None:
            pairs.append(("against", "this", "--against tree vs this tree"))
        for old_k, new_k, what in pairs:
            old, new = times[env, old_k], times[env, new_k]
            mo, mn = statistics.median(old), statistics.median(new)
            lo, ln = min(old), min(new)
            print(f"{env} mixed pack of {size}, {what}: median {mo:.2f} -> {mn:.2f} ms/update "
                  f"(x{mo / mn:.2f}); min {lo:.2f} -> {ln:.2f} (x{lo / ln:.2f})")  # fmt: skip


if __name__ == "__main__":
    main()
