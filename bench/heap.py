"""Whole epochs with glibc's default heap against a kept heap (fixed mmap and trim thresholds).

An update loop on one synthetic batch (bench/aux_passes.py, bench/precision.py) allocates and
frees the same tensors at every step, and glibc's dynamic thresholds unmap or trim them, so the
next step faults them in again: HalfCheetah's pack of 18 took ~520 minor faults and 6.4 ms per
update there, 4.4-4.9 ms with the heap kept. Whole epochs do not show it (2026-12-15: default /
kept x1.00 HalfCheetah 18, x1.03 Ant 9, x1.00 Humanoid 3; ~2,500 faults per epoch, not per
update), so the trainer leaves glibc's defaults alone; benches that time updates on synthetic
batches call :func:`keep_heap` for steadier numbers.

Each configuration trains in a fresh process per measurement, one untimed epoch then ``--epochs``
timed ones (checkpoints included, as the runner's epochs), with the heap kept (:func:`keep_heap`)
or glibc's defaults; the two alternate over ``--rounds``. Printed per configuration: seconds per
epoch (median), minor page faults per epoch, and default / kept.

    OMP_NUM_THREADS=1 .venv/bin/python bench/heap.py [--rounds 2] [--epochs 1] [--quick]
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
from pathlib import Path  # noqa: E402

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc's <malloc.h>


def keep_heap() -> bool:
    """Fixed glibc thresholds for this process: blocks below 64 MB stay in the heap when freed,
    and the heap's top is trimmed only above 512 MB free. False where the C library is not glibc."""
    import ctypes
    import platform

    if platform.libc_ver()[0] != "glibc":
        return False
    libc = ctypes.CDLL("libc.so.6")
    return bool(libc.mallopt(M_MMAP_THRESHOLD, 64 << 20)) & bool(libc.mallopt(M_TRIM_THRESHOLD, 512 << 20))


ARMS = ([], ["tc"], ["prop"], ["caus"], ["repeat"], ["predict"])  # figure 5's
CONFIGS = {  # name: (env, aux sets of the pack's arms, seeds per arm)
    "HalfCheetah-v5 figure-5 pack of 18": ("HalfCheetah-v5", ARMS, 3),
    "Ant-v5 pack of 9 (no aux, tc, prop)": ("Ant-v5", ARMS[:3], 3),
    "Humanoid-v5 caus pack of 3": ("Humanoid-v5", (["caus"],), 3),
}
QUICK = {"HalfCheetah-v5 figure-5 pack of 3": ("HalfCheetah-v5", ARMS[:3], 1)}


def child(name: str, kept: bool, epochs: int, quick: bool) -> None:
    """One measurement in this process: prints {"s": seconds per epoch, "faults": per epoch}."""
    import resource
    import tempfile
    import time

    import torch

    from roboaux_lab.config import make_config
    from roboaux_lab.train import loop
    from roboaux_lab.train.sink import MemorySink

    if kept:
        assert keep_heap(), "glibc's mallopt refused the thresholds"
    torch.set_num_threads(1)
    env, arms, seeds = (QUICK if quick else CONFIGS)[name]
    over: dict[str, object] = {"env.id": env}
    if quick:
        over |= {"loop.cycles": 2, "loop.eval_every": 0}
    cfgs = [make_config(overrides={**over, "aux.losses": a, "seed": s}) for a in arms for s in range(seeds)]
    with tempfile.TemporaryDirectory(prefix="roboaux-heap-") as tmp:
        workdirs = [Path(tmp) / f"m{s}" for s in range(len(cfgs))]
        for w in workdirs:
            w.mkdir()
        t = loop.PackTrainer(cfgs, MemorySink(), workdirs)
        t._epoch()  # warm-up cycles, first allocations: untimed
        f0, t0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt, time.perf_counter()
        for _ in range(epochs):
            t._epoch()  # checkpoints included, as the runner's epochs
        f1, t1 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt, time.perf_counter()
    torch.set_flush_denormal(False)
    print(json.dumps({"s": (t1 - t0) / epochs, "faults": (f1 - f0) / epochs}))


def measure(name: str, kept: bool, epochs: int, quick: bool) -> dict[str, float]:
    cmd = [sys.executable, __file__, "--child", name, "--epochs", str(epochs)]
    cmd += ["--kept"] if kept else []
    cmd += ["--quick"] if quick else []
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--epochs", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="a tiny pack, 2 cycles: a check")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--kept", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        child(a.child, a.kept, a.epochs, a.quick)
        return
    configs = QUICK if a.quick else CONFIGS
    print(f"seconds per epoch (median of {a.rounds} processes, alternating); minor faults per epoch")
    for name in configs:
        runs: dict[bool, list[dict[str, float]]] = {False: [], True: []}
        for r in range(a.rounds):
            for kept in (False, True) if r % 2 == 0 else (True, False):
                runs[kept].append(measure(name, kept, a.epochs, a.quick))
                mode = "kept" if kept else "default"
                print(f"  {name}, {mode}: {runs[kept][-1]['s']:.2f} s", file=sys.stderr)
        s = {k: statistics.median(x["s"] for x in v) for k, v in runs.items()}
        f = {k: statistics.median(x["faults"] for x in v) for k, v in runs.items()}
        print(f"{name:<40} default {s[False]:7.2f} s ({f[False]:8.0f} faults)   kept {s[True]:7.2f} s "
              f"({f[True]:8.0f} faults)   default / kept x{s[False] / s[True]:.2f}", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
