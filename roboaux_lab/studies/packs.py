"""The packs a study's claims form, and the order the runner claims them in (torch-free).

Jobs with equal pack keys (:func:`roboaux_lab.config.pack_key`: they differ only in seed and
aux-step fields) may train as one pack. :func:`plan_packs` cuts each key's jobs, in study order,
into packs of its size, then orders the packs for the workers (:func:`balanced_order` of their
:func:`~roboaux_lab.studies.cost.pack_seconds` at the table's rates). The runner claims in exactly
that order (its jobs, pack after pack, are the claim's ``order``), so on a fresh store the claims
form exactly these packs.

Why this order: the workers pull packs greedily (:func:`~roboaux_lab.studies.cost.schedule`), so
the order decides which worker trains what and how long one sits idle at the end. In study order
(env-major) a study ends on its costliest env (HumanoidStandup), one worker training a big pack
for hours alone. Longest first (LPT list scheduling, within 4/3 of the best split) ends on the
small packs instead, but with a handful of similar packs it still leaves a tail: bench/study.py's
11 measured packs of individual-losses (2026-12-15) end at 10.90 h longest first, against 10.43 h
for half their sum. :func:`balanced_order` starts from LPT, improves its split of the packs into
one bin per worker (Karmarkar-Karp and pair swaps), then lists each bin longest first, interleaved
by start time, which greedy claiming turns back into that split; it keeps whichever order
simulates shorter, LPT on ties. On those 11 durations it ends at 10.45 h; the plan's order (made
from estimated costs) ends at 10.55 h over the measured ones, the old costliest-first plan at
10.95 h. The study's stored order stays the report order; only the claim order differs.
"""

from __future__ import annotations

import bisect
import heapq
from collections.abc import Mapping, Sequence

from roboaux_lab.studies.cost import Done, pack_seconds, schedule
from roboaux_lab.studies.expand import JobSpec

MODEL_ERROR = 0.03
"""The cost model's error on measured packs (rms, :data:`~roboaux_lab.studies.cost.AUX_FACTORS`):
the plan takes the balanced order only where it is estimated this much shorter than longest
first, since on packs the model misjudges a balanced split can end later (joint-losses with the
old sum-of-extras factors: 3.7 h against 3.4 h)."""
Bins = list[list[int]]
"""Indices of durations, one list per worker."""


def key_packs(jobs: Sequence[JobSpec], sizes: Mapping[str, int]) -> list[list[JobSpec]]:
    """Each pack key's jobs, in the given order, cut into packs of ``sizes[key]`` (1 if absent)."""
    by_key: dict[str, list[JobSpec]] = {}
    for j in jobs:
        by_key.setdefault(j.pack_key, []).append(j)
    packs: list[list[JobSpec]] = []
    for key, members in by_key.items():
        n = sizes.get(key, 1)
        if not isinstance(n, int) or n < 1:
            raise ValueError(f"pack size of key {key[:12]} must be an int >= 1, got {n!r}")
        packs += [members[i : i + n] for i in range(0, len(members), n)]
    return packs


def plan_packs(
    jobs: Sequence[JobSpec], sizes: Mapping[str, int], workers: int = 2, done: Done | None = None
) -> list[list[JobSpec]]:
    """The packs the claims form from a fresh store, in claim order (:func:`balanced_order`).

    Args:
        jobs: The jobs to run, in study order.
        sizes: The most members per pack, by pack key (a key missing here packs 1 job).
        workers: Workers claiming the study's packs (on every host together).
        done: Epochs the store already holds, by job hash: a resumed study orders its packs by
            what they have left.
    """
    packs = key_packs(jobs, sizes)
    costs = [pack_seconds(p, done=done) for p in packs]
    keys = [p[0].pack_key for p in packs]
    short = {i for i, p in enumerate(packs) if len(p) < sizes.get(keys[i], 1)}
    lpt = _short_last(sorted(range(len(packs)), key=lambda i: (-costs[i], i)), keys, short)
    mine = _short_last(balanced_order(costs, workers), keys, short)
    span = {name: schedule([costs[i] for i in o], workers) for name, o in (("lpt", lpt), ("mine", mine))}
    better = span["mine"] < span["lpt"] * (1 - MODEL_ERROR)  # a gain the cost model can tell
    return [packs[i] for i in (mine if better else lpt)]


def _short_last(order: list[int], keys: Sequence[str], short: set[int]) -> list[int]:
    """``order`` with each short pack (a key's remainder) in its key's last slot: a claim takes up
    to a pack's size of the key's jobs from its first one on, so a short pack before another pack
    of its key would take that one's jobs too. Packs of full size may come in any order."""
    out = list(order)
    final_slot = {keys[i]: s for s, i in enumerate(order)}
    for s, i in enumerate(order):
        if i in short and final_slot[keys[i]] != s:
            out[s], out[final_slot[keys[i]]] = out[final_slot[keys[i]]], i
    return out


def balanced_order(durations: Sequence[float], workers: int) -> list[int]:
    """Indices of ``durations`` in an order whose greedy schedule over ``workers`` workers
    (:func:`~roboaux_lab.studies.cost.schedule`) ends no later than longest first (LPT), and
    earlier where a better split of the durations into one bin per worker is found. Deterministic
    (ties in index order); about n log n per improving step."""
    lpt = sorted(range(len(durations)), key=lambda i: (-durations[i], i))
    w = max(workers, 1)
    if w == 1 or len(durations) <= w:
        return lpt
    best, best_s = lpt, schedule([durations[i] for i in lpt], w)
    for bins in (_lpt_bins(durations, lpt, w), _kk_bins(durations, lpt, w)):
        order = _interleave(durations, _improve(durations, bins))
        s = schedule([durations[i] for i in order], w)
        if s < best_s - 1e-9 * max(best_s, 1.0):
            best, best_s = order, s
    return best


def _lpt_bins(d: Sequence[float], lpt: Sequence[int], w: int) -> Bins:
    free = [(0.0, b) for b in range(w)]
    bins: Bins = [[] for _ in range(w)]
    for i in lpt:
        load, b = heapq.heappop(free)
        bins[b].append(i)
        heapq.heappush(free, (load + d[i], b))
    return bins


def _kk_bins(d: Sequence[float], lpt: Sequence[int], w: int) -> Bins:
    """Karmarkar-Karp's differencing for ``w`` bins: merge the two partitions of largest spread,
    the heaviest bin of one with the lightest of the other, until one partition is left."""
    heap: list[tuple[float, int, list[tuple[float, list[int]]]]] = []
    for rank, i in enumerate(lpt):
        part = [(d[i], [i])] + [(0.0, []) for _ in range(w - 1)]
        heap.append((-d[i], rank, part))
    heapq.heapify(heap)
    while len(heap) > 1:
        _, rank, a = heapq.heappop(heap)
        _, _, b = heapq.heappop(heap)
        merged = [(la + lb, xa + xb) for (la, xa), (lb, xb) in zip(a, reversed(b), strict=True)]
        merged.sort(key=lambda x: -x[0])
        heapq.heappush(heap, (merged[-1][0] - merged[0][0], rank, merged))
    return [sorted(x, key=lambda i: (-d[i], i)) for _, x in heap[0][2]]


def _improve(d: Sequence[float], bins: Bins) -> Bins:
    """Move or swap items between the heaviest bin and another while that lowers the heaviest: per
    step the best move of each item of the heaviest bin (a bisection in the other's sorted items)."""
    bins = [list(b) for b in bins]
    loads = [sum(d[i] for i in b) for b in bins]
    tol = 1e-12 * max(sum(loads), 1.0)
    for _ in range(4 * sum(len(b) for b in bins)):  # each step lowers the sorted loads; a cap all the same
        h = max(range(len(bins)), key=lambda b: (loads[b], -b))
        best: tuple[float, int, int, int] | None = None  # (new pair max, bin, item out, item in or -1)
        for b in range(len(bins)):
            gap = loads[h] - loads[b]
            if b == h or gap <= tol:
                continue
            other = sorted(bins[b], key=lambda i: (d[i], i))
            values = [0.0] + [d[j] for j in other]  # 0: a move, no item back
            for i in bins[h]:
                want = d[i] - gap / 2  # the item back that evens the two bins
                k = bisect.bisect_left(values, want)
                for c in (k - 1, k):
                    if 0 <= c < len(values) and tol < d[i] - values[c] < gap - tol:
                        new_max = max(loads[h] - d[i] + values[c], loads[b] + d[i] - values[c])
                        cand = (new_max, b, i, other[c - 1] if c else -1)
                        best = cand if best is None or cand < best else best
        if best is None:
            break
        _, b, i, j = best
        bins[h].remove(i)
        bins[b].append(i)
        loads[h] -= d[i]
        loads[b] += d[i]
        if j >= 0:
            bins[b].remove(j)
            bins[h].append(j)
            loads[h] += d[j]
            loads[b] -= d[j]
    return bins


def _interleave(d: Sequence[float], bins: Bins) -> list[int]:
    """Each bin longest first, all items listed by start time (then longest first: workers free at
    once take them in any order): the order in which greedy claiming starts them, so it realises
    ``bins`` while no bin runs dry before another's last start."""
    starts: list[tuple[float, float, int]] = []
    for b in bins:
        t = 0.0
        for i in sorted(b, key=lambda i: (-d[i], i)):
            starts.append((t, -d[i], i))
            t += d[i]
    return [i for _, _, i in sorted(starts)]


def claim_order(packs: Sequence[Sequence[JobSpec]]) -> tuple[str, ...]:
    """The job hashes the claim walks, pack after pack."""
    return tuple(j.hash for p in packs for j in p)
