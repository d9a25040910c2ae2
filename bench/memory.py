"""Peak RSS of a full-budget Humanoid-v5 pack (one member, or ``--members N``) with full 1e6-row replays.

No million real steps: a PackTrainer is built as a full-budget run builds it (Humanoid-v5, all
four aux losses, replay_size 1,000,000, eval env included), then its replay is filled directly
with real Humanoid transitions (a pool of random-action steps, episodes ending every ~25 steps
as in early Humanoid training, tiled over all rows, so every page of every obs row is written),
then it runs one rollout cycle and a few train cycles, and writes checkpoints to a temp dir:

1. as designed: an incremental checkpoint holding only the last epoch's 2,000 new rows;
2. a full checkpoint: the whole replay appended at once (the first save after a long gap, and
   the files a resume reads);
3. a resume: ``load_replay`` of those full replay files.

Peak RSS is the kernel's high-water mark (``ru_maxrss``) read after each phase, cross-checked
by a psutil thread sampling RSS every 5 ms.

With ``--members N`` the pack has N members (seeds 0..N-1: the same shapes as any mixed pack), each
replay filled, each checkpointed in full and resumed, one after another as the trainer does; the
report then gives the pack's peak and its cost per member, what runner/memory.py's
``pack_bytes`` estimates for it, and the largest pack the runner forms on this machine.

Measured (2-core dev machine, 23.5 GiB): one member peaks at 1.86 GB RSS in every phase; the full
checkpoint and the resume add nothing (rows go from the ring to the files with ``tofile`` and come
back with ``readinto``: no copy). What grows while a full checkpoint is written is the page cache
(the 1.5 GB of files, reclaimable), not the process: a pack of N peaks at N x a member plus the
process once, not N x (member + files).

    .venv/bin/python bench/memory.py                # 1e6 transitions: ~1 min, 1.9 GB RSS, ~1.5 GB temp disk
    .venv/bin/python bench/memory.py --quick        # 100,000 transitions
    .venv/bin/python bench/memory.py --members 5    # a pack of 5: ~4 min, ~8 GB RSS, ~7.5 GB temp disk
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import psutil  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)

from roboaux_lab.agent.envs import make_env  # noqa: E402
from roboaux_lab.config import make_config  # noqa: E402
from roboaux_lab.runner.memory import PROCESS_BYTES, RAM_SHARE, member_bytes, pack_bytes  # noqa: E402
from roboaux_lab.train import checkpoint as ckpt  # noqa: E402
from roboaux_lab.train.loop import PackTrainer  # noqa: E402
from roboaux_lab.train.metrics import CycleStats  # noqa: E402
from roboaux_lab.train.resume import member_state  # noqa: E402
from roboaux_lab.train.sink import MemorySink  # noqa: E402

ENV_ID = "Humanoid-v5"
AUX = ("tc", "prop", "caus", "repeat")
CAPACITY = 1_000_000
TARGET_BYTES = 2 * 10**9  # "2 GB"
GB, GIB, MB = 1e9, 2**30, 1e6


# --- RSS --------------------------------------------------------------------------------------


def peak_rss() -> int:
    """High-water RSS of this process in bytes (ru_maxrss is KiB on Linux, bytes on macOS)."""
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r if sys.platform == "darwin" else r * 1024


class RssSampler:
    """A thread that samples psutil RSS; ``peak`` is the largest sample since the last reset."""

    def __init__(self, interval: float = 0.005) -> None:
        self.proc = psutil.Process()
        self.interval = interval
        self.peak = self.rss()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            self.peak = max(self.peak, self.proc.memory_info().rss)
            time.sleep(self.interval)

    def rss(self) -> int:
        return self.proc.memory_info().rss

    def reset(self) -> None:
        self.peak = self.rss()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()


@dataclass
class Phase:
    name: str
    seconds: float
    rss: int
    sampled_peak: int
    """psutil's largest sample during this phase."""
    maxrss: int
    """ru_maxrss read at the end of this phase (the kernel updates it lazily, so it can lag)."""
    peak: int
    """The peak up to the end of this phase: the largest of all of the above so far."""
    own_peak: int
    """This phase's own peak: its psutil samples, and ru_maxrss where this phase raised it."""


# --- filling the replay -----------------------------------------------------------------------


@dataclass
class Pool:
    obs: np.ndarray
    act: np.ndarray
    rew: np.ndarray
    term: np.ndarray
    trunc: np.ndarray
    next_obs: np.ndarray
    episode: np.ndarray


def collect_pool(trainer: PackTrainer, steps: int, seed: int = 0) -> Pool:
    """Real Humanoid transitions under uniform random actions (stored as the trainer stores
    them: float32, actions in [-1, 1]); the pool ends at an episode end."""
    env = make_env(trainer.cfg.env.id, trainer.cfg.env.kwargs)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    keys = ("obs", "act", "rew", "term", "trunc", "next_obs", "episode")
    rows: dict[str, list[Any]] = {k: [] for k in keys}
    ep = 0
    while True:
        a = rng.uniform(-1.0, 1.0, trainer.act_dim).astype(np.float32)
        obs1, r, term, trunc, _ = env.step(trainer.centre + trainer.half * a)
        for k, v in (
            ("obs", obs),
            ("act", a),
            ("rew", r),
            ("term", term),
            ("trunc", trunc),
            ("next_obs", obs1),
            ("episode", ep),
        ):
            rows[k].append(v)
        if term or trunc:
            ep += 1
            obs, _ = env.reset()
            if len(rows["obs"]) >= steps:
                break
        else:
            obs = obs1
    env.close()
    return Pool(
        obs=np.asarray(rows["obs"], np.float32),
        act=np.asarray(rows["act"], np.float32),
        rew=np.asarray(rows["rew"], np.float32),
        term=np.asarray(rows["term"], bool),
        trunc=np.asarray(rows["trunc"], bool),
        next_obs=np.asarray(rows["next_obs"], np.float32),
        episode=np.asarray(rows["episode"], np.int64),
    )


def fill_replay(trainer: PackTrainer, n: int, pool: Pool, s: int = 0) -> None:
    """Write n transitions into member s's rows with the layout PackReplay.add gives them."""
    rp = trainer.replay
    size = len(pool.obs)
    pool_eps = int(pool.episode[-1]) + 1
    c = f = ep_off = 0
    while c < n:
        m = min(size, n - c)
        sl = slice(c, c + m)
        rp.obs[s, sl] = pool.obs[:m]
        rp.act[s, sl] = pool.act[:m]
        rp.rew[s, sl] = pool.rew[:m]
        rp.term[s, sl] = pool.term[:m]
        rp.trunc[s, sl] = pool.trunc[:m]
        rp.episode[s, sl] = pool.episode[:m] + ep_off
        ended = np.flatnonzero(pool.term[:m] | pool.trunc[:m])
        if c + m == n and (ended.size == 0 or ended[-1] != m - 1):
            rp.trunc[s, n - 1] = True  # close the last episode so every stored s_{t+1} is real
            ended = np.append(ended, m - 1)
        fi = np.arange(f, f + ended.size)
        rp.final_obs[s, fi] = pool.next_obs[ended]
        rp.fidx[s, c + ended] = fi  # the other rows keep np.full's -1
        f += ended.size
        ep_off += pool_eps
        c += m
    rp.count[s], rp.final_count[s] = n, f
    m_rt = trainer.members[s]
    m_rt.episode = int(rp.episode[s, n - 1]) + 1
    m_rt.episodes = m_rt.episode
    m_rt.total_steps = n
    # observation statistics as if the n stored observations had been seen (the pool's, scaled)
    norm = trainer.obs_norm
    norm.sum[s] += pool.obs.sum(0, dtype=np.float64) * (n / size)
    norm.sumsq[s] += np.square(pool.obs, dtype=np.float64).sum(0) * (n / size)
    norm.count[s] += n


# --- sizes ------------------------------------------------------------------------------------

REPLAY_FIELDS = ("obs", "final_obs", "act", "rew", "term", "trunc", "fidx", "episode")


def replay_sizes(trainer: PackTrainer, s: int = 0) -> list[dict[str, Any]]:
    """Allocated bytes (capacity rows) and touched bytes (rows written; fidx is np.full: all)."""
    rp = trainer.replay
    stored = rp.size(s)
    finals = int(min(rp.final_count[s], rp.capacity))
    out = []
    for name in REPLAY_FIELDS:
        a = getattr(rp, name)
        row = a[s, 0].nbytes
        rows = {"final_obs": finals, "fidx": rp.capacity}.get(name, stored)
        out.append(
            {
                "name": name,
                "dtype": str(a.dtype),
                "shape": list(a.shape),
                "allocated": int(a[s].nbytes),
                "touched": int(rows * row),
            }
        )
    return out


def sb3_replay_bytes(
    obs_dim: int, act_dim: int, obs_dtype: np.dtype, act_dtype: np.dtype, capacity: int = CAPACITY
) -> dict[str, int]:
    """What SB3's ReplayBuffer (n_envs=1, optimize_memory_usage=False) allocates: observations
    and next_observations in the observation space's dtype (float64 for MuJoCo), actions in
    the action dtype, rewards / dones / timeouts float32."""
    o = np.dtype(obs_dtype).itemsize
    return {
        "observations": capacity * obs_dim * o,
        "next_observations": capacity * obs_dim * o,
        "actions": capacity * act_dim * np.dtype(act_dtype).itemsize,
        "rewards": capacity * 4,
        "dones": capacity * 4,
        "timeouts": capacity * 4,
    }


def sb3_check(obs_space: Any, act_space: Any, capacity: int) -> int | None:
    """The same total, read from a real (lazily allocated, never filled) SB3 ReplayBuffer."""
    try:
        from stable_baselines3.common.buffers import ReplayBuffer
    except ImportError:
        return None
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # its "not enough memory" warning: we never fill it
        buf = ReplayBuffer(capacity, obs_space, act_space, device="cpu")
    total = sum(
        getattr(buf, k).nbytes
        for k in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
    )
    del buf
    return int(total)


# --- the run ----------------------------------------------------------------------------------


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run(
    n: int, train_cycles: int, pool_steps: int, tmp_root: Path | None, members: int = 1
) -> dict[str, Any]:
    sampler = RssSampler()
    phases: list[Phase] = []
    t = time.perf_counter()

    def mark(name: str) -> None:
        nonlocal t
        now = time.perf_counter()
        rss, sampled, maxrss = sampler.rss(), sampler.peak, peak_rss()
        before = phases[-1].peak if phases else 0
        raised = maxrss if maxrss > (phases[-1].maxrss if phases else 0) else 0
        phases.append(
            Phase(
                name,
                now - t,
                rss,
                sampled,
                maxrss,
                max(before, rss, sampled, maxrss),
                max(rss, sampled, raised),
            )
        )
        p = phases[-1]
        log(f"  {name:<58} rss {p.rss / MB:8,.0f} MB  peak {p.peak / MB:8,.0f} MB  [{p.seconds:5.1f}s]")
        sampler.reset()
        t = time.perf_counter()

    mark("imports (torch, gymnasium, roboaux_lab)")
    cfgs = [
        make_config(
            budget="full",
            overrides={"env.id": ENV_ID, "aux.losses": list(AUX), "ddpg.replay_size": CAPACITY, "seed": s},
        )
        for s in range(members)
    ]
    cfg = cfgs[0]
    trainer = PackTrainer(cfgs, MemorySink())
    mark(f"PackTrainer ({members} member{'s' * (members > 1)}, envs, networks, empty 1e6 replays)")
    pool = collect_pool(trainer, pool_steps)
    mark(f"real transition pool ({len(pool.obs):,} random-action steps)")
    for s in range(members):
        fill_replay(trainer, n, pool, s)
    mark(f"replay{'s' * (members > 1)} filled to {n:,} transitions" + (" each" if members > 1 else ""))
    touched_after_fill = sum(r["touched"] for r in replay_sizes(trainer))

    lp = cfg.loop
    trainer.cycles_done = lp.warmup_cycles + 1  # past the warm-up, as in any later epoch
    ep_r: list[list[float]] = [[] for _ in cfgs]
    ep_l: list[list[int]] = [[] for _ in cfgs]
    acts: list[list[np.ndarray]] = [[] for _ in cfgs]
    trainer._rollout(ep_r, ep_l, acts)
    torch.set_grad_enabled(True)
    for c in range(train_cycles):
        last = c == train_cycles - 1
        trainer._train_cycle(CycleStats(members), grads=last, diagnose=last and lp.diag_every_epoch)
    mark(f"1 rollout cycle + {train_cycles} train cycles ({train_cycles * lp.train_steps} updates)")
    peak_training = phases[-1].peak

    rp = trainer.replay
    count, final_count = int(rp.count[0]), int(rp.final_count[0])
    epoch_steps = lp.cycles * lp.rollout_steps
    last_rows = np.arange(count - epoch_steps, count) % rp.capacity
    tmp = Path(tempfile.mkdtemp(prefix="roboaux-mem-", dir=tmp_root))
    try:
        # 1. incremental, as designed: only the last epoch's rows are new
        state = member_state(trainer, 0)
        state["replay_saved"] = {
            "count": count - epoch_steps,
            "final_count": final_count - int((rp.fidx[0, last_rows] >= 0).sum()),
        }
        ckpt.save_member(tmp / "incremental", state, rp, 0)
        mark(f"checkpoint, incremental (last epoch's {epoch_steps:,} rows)")
        peak_incremental = phases[-1].peak
        # 2. a full checkpoint: every row appended at once, member after member as save_checkpoints does
        for s in range(members):
            state = member_state(trainer, s)
            state["replay_saved"] = {"count": 0, "final_count": 0}
            ckpt.save_member(tmp / f"full{s}", state, rp, s)
        each = " of each member" if members > 1 else ""
        mark(f"checkpoint, full (all {count:,} rows at once{each})")
        peak_as_called = phases[-1].peak
        files = {p.name: p.stat().st_size for p in sorted((tmp / "full0").rglob("*")) if p.is_file()}
        # 3. resume: refill the rings from the full files
        for s in range(members):
            saved = ckpt.load_member(tmp / f"full{s}")["replay_saved"]
            ckpt.load_replay(tmp / f"full{s}", rp, s, saved)
        mark(f"resume: load_replay of {saved['count']:,} rows{each}")
        peak_resume = phases[-1].peak
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    sampler.stop()

    env = trainer.envs[0]
    obs_dim, act_dim = trainer.obs_dim, trainer.act_dim
    sb3 = sb3_replay_bytes(obs_dim, act_dim, env.observation_space.dtype, env.action_space.dtype)
    return {
        "members": members,
        "estimate": pack_bytes(cfgs, obs_dim, act_dim),
        "member_estimate": member_bytes(cfg, obs_dim, act_dim),
        "n": n,
        "capacity": CAPACITY,
        "obs_dim": obs_dim,
        "act_dim": act_dim,
        "episodes_stored": int(rp.final_count[0]),
        "train_cycles": train_cycles,
        "phases": [vars(p) for p in phases],
        "replay": replay_sizes(trainer),
        "touched_after_fill": touched_after_fill,
        "fill_rss_delta": phases[3].rss - phases[2].rss,
        "peak_training": peak_training,
        "peak_incremental": peak_incremental,
        "peak_full_checkpoint": peak_as_called,
        "peak_resume": peak_resume,
        "sampled_peak_max": max(p.sampled_peak for p in phases),
        "maxrss_final": peak_rss(),
        "checkpoint_files": files,
        "sb3": sb3,
        "sb3_total": sum(sb3.values()),
        "sb3_checked": sb3_check(env.observation_space, env.action_space, CAPACITY),
    }


def fmt(b: float) -> str:
    return f"{b / GB:.2f} GB = {b / GIB:.2f} GiB"


def report(res: dict[str, Any], meta: dict[str, Any]) -> None:
    n, cap = res["n"], res["capacity"]
    print(
        f"\nroboaux-lab memory benchmark  {meta['date']}   {meta['cpu']}; python {meta['python']}, "
        f"torch {meta['torch']}, numpy {meta['numpy']}"
    )
    k = res["members"]
    who = "one full-budget member" if k == 1 else f"a pack of {k} full-budget members"
    print(
        f"{who} of {ENV_ID} (obs {res['obs_dim']}, act {res['act_dim']}), "
        f"aux {', '.join(AUX)}, "
        f"replay_size {cap:,}; each replay filled with {n:,} real transitions "
        f"({res['episodes_stored']:,} episodes)" + ("   [--quick]" if meta["quick"] else "")
    )
    print(
        f"\n{'phase':<60}{'RSS at end':>13}{'psutil peak':>13}{'ru_maxrss':>12}{'peak so far':>14}{'time':>8}"
    )
    for p in res["phases"]:
        print(
            f"{p['name']:<60}{p['rss'] / MB:>10,.0f} MB{p['sampled_peak'] / MB:>10,.0f} MB"
            f"{p['maxrss'] / MB:>9,.0f} MB{p['peak'] / MB:>11,.0f} MB{p['seconds']:>7.1f}s"
        )
    print(
        "(psutil peak: sampled every 5 ms within the phase; ru_maxrss: the kernel's high-water mark, "
        "read at the phase's end)"
    )
    fidx = res["replay"][REPLAY_FIELDS.index("fidx")]["touched"]
    print(
        f"\nfill check: RSS grew {res['fill_rss_delta'] / MB:,.0f} MB while filling; the rows written hold "
        f"{(res['touched_after_fill'] - fidx) / MB:,.0f} MB (fidx was already resident: np.full)"
    )
    print(f"\n{'replay array (member 0)':<26}{'dtype':>8}{'allocated':>14}{'written':>14}")
    for r in res["replay"]:
        print(f"{r['name']:<26}{r['dtype']:>8}{r['allocated'] / MB:>11,.0f} MB{r['touched'] / MB:>11,.0f} MB")
    alloc = sum(r["allocated"] for r in res["replay"])
    touched = sum(r["touched"] for r in res["replay"])
    print(
        f"{'total':<26}{'':>8}{alloc / MB:>11,.0f} MB{touched / MB:>11,.0f} MB"
        "   (np.zeros pages cost RSS only once written)"
    )
    print(
        "\ncheckpoint files written by the full save: "
        + ", ".join(f"{k} {v / MB:,.1f} MB" for k, v in res["checkpoint_files"].items())
    )

    target = TARGET_BYTES
    ok = {True: "within", False: "OVER"}
    per_row = (touched - fidx) / n  # bytes written per stored transition (final_obs share included)
    at_cap = touched + (cap - n) * per_row
    train_peak = res["peak_training"]
    train_proj = train_peak + (cap - n) * per_row
    own = {p["name"]: p["own_peak"] for p in res["phases"]}
    names = [p["name"] for p in res["phases"]]
    rows = [  # (label, phase, its peak measured here); transients beyond training scale with the rows
        ("training (fill + rollout + train cycles)", None, train_peak),
        ("incremental checkpoint (as designed)", names[5], max(train_peak, own[names[5]])),
        ("full checkpoint (every row at once)", names[6], max(train_peak, own[names[6]])),
        ("resume (load_replay of the full files)", names[7], max(train_peak, own[names[7]])),
    ]
    scale = cap / n
    if k > 1:  # the 2 GB target is one member's
        pack_report(res, per_row)
        return
    print(
        f"\npeak RSS vs the 2 GB target ({fmt(target)})"
        + (
            f"; projected to {cap:,} transitions: +{per_row:,.0f} B per stored transition, transients above "
            f"the training peak x{scale:g}"
            if n < cap
            else ""
        )
        + ":"
    )
    for label, _, b in rows:
        line = f"  {label:<48}{b / GB:6.2f} GB  {ok[b <= target]:>6} target"
        if n < cap:
            proj = train_proj + (b - train_peak) * scale
            line += f"   | projected {proj / GB:5.2f} GB  {ok[proj <= target]:>6} target"
        print(line)
    print(
        f"  (whole run: psutil sampled peak {fmt(res['sampled_peak_max'])}, "
        f"ru_maxrss {fmt(res['maxrss_final'])})"
    )
    print(
        "  checkpoints append only the rows stored since the previous one, straight from the ring's "
        "memory (tofile); a resume reads the files straight into the ring (readinto)."
    )
    pack_report(res, per_row)
    print(
        f"\nSB3 ReplayBuffer for the same {cap:,} transitions "
        f"(float64 obs and next_obs, {res['obs_dim']}-dim):"
    )
    for k, v in res["sb3"].items():
        print(f"  {k:<20}{v / MB:>9,.0f} MB")
    chk = res["sb3_checked"]
    print(
        f"  {'total':<20}{res['sb3_total'] / MB:>9,.0f} MB = {fmt(res['sb3_total']).strip()}"
        + (f"; a real SB3 ReplayBuffer allocates {chk / MB:,.0f} MB" if chk else "")
        + f"; roboaux's replay at {cap:,} transitions: {at_cap / MB:,.0f} MB "
        + ("measured" if n >= cap else "projected")
        + f" ({res['sb3_total'] / at_cap:.1f}x less)"
    )
    obs_only = res["sb3_total"] - res["sb3"]["next_observations"]
    print(
        f"  (SB3 optimize_memory_usage=True drops next_observations: {fmt(obs_only).strip()}, "
        "allowed only with handle_timeout_termination=False)"
    )


def pack_report(res: dict[str, Any], per_row: float) -> None:
    """The pack's peak against runner/memory.py's estimate, and the largest pack the runner forms."""
    k, n, cap = res["members"], res["n"], res["capacity"]
    peak = max(res["sampled_peak_max"], res["maxrss_final"], *(p["peak"] for p in res["phases"]))
    proj = peak + (cap - n) * per_row * k  # every member's rows up to the capacity
    what = "measured" if n >= cap else f"projected to {cap:,} transitions each"
    print(
        f"\npack of {k}: peak RSS {fmt(proj)} ({what}); runner/memory.py pack_bytes estimates "
        f"{fmt(res['estimate'])} ({res['estimate'] / proj:.2f}x)"
    )
    each = (proj - PROCESS_BYTES) / k
    print(
        f"  per member above the process ({PROCESS_BYTES / MB:,.0f} MB): {each / MB:,.0f} MB "
        f"measured, member_bytes {res['member_estimate'] / MB:,.0f} MB"
    )
    ram = psutil.virtual_memory().total
    budget = ram / 2 * RAM_SHARE
    largest = max(1, int((budget - PROCESS_BYTES) // res["member_estimate"]))
    print(
        f"  the runner's largest full-budget {ENV_ID} pack here, 2 workers: {largest} members "
        f"({RAM_SHARE:.0%} of {fmt(ram)} / 2 = {fmt(budget)} per worker; both workers at it: "
        f"{fmt(2 * (PROCESS_BYTES + largest * res['member_estimate']))} by the estimate)"
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fill 100,000 transitions instead of 1,000,000")
    p.add_argument("--transitions", type=int, help="transitions to fill (default 1,000,000; --quick 100,000)")
    p.add_argument("--train-cycles", type=int, default=3, help="train cycles of 50 updates (default 3)")
    p.add_argument("--tmp", type=Path, help="folder for the temporary checkpoints (default: system temp)")
    p.add_argument("--json", type=Path, metavar="PATH", help="also write the results as JSON")
    p.add_argument("--members", type=int, default=1, help="pack members (default 1)")
    a = p.parse_args(argv)
    n = a.transitions or (100_000 if a.quick else CAPACITY)
    if not 2_000 < n <= CAPACITY or a.train_cycles < 1 or a.members < 1:
        p.error(f"--transitions must be in (2000, {CAPACITY}], --train-cycles and --members >= 1")
    meta = {
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "cpu": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "quick": a.quick,
    }
    try:
        meta["cpu"] = next(
            line.split(":", 1)[1].strip()
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if line.startswith("model name")
        )
    except (OSError, StopIteration):
        pass
    log(f"memory benchmark: {ENV_ID}, {a.members} member(s), {n:,} transitions each")
    res = run(n, a.train_cycles, 3_000, a.tmp, a.members)
    report(res, meta)
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps({"machine": meta, **res}, indent=2, default=str) + "\n")
        print(f"\nresults written to {a.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
