"""Members' curves from a MemorySink, compared bit for bit: what the pack == alone tests share."""

from __future__ import annotations

import math
from typing import Any

import torch

from roboaux_lab.config import RunConfig
from roboaux_lab.train.loop import train_pack
from roboaux_lab.train.sink import MemorySink

TIMING = ("perf/", "total/duration")
"""Metric prefixes that are timings (they differ between any two runs)."""
Curve = list[tuple[int, dict[str, float]]]


def curves(sink: MemorySink, member: int) -> Curve:
    """A member's epoch metrics, less the timings."""
    return [
        (ep, {k: v for k, v in m.items() if not k.startswith(TIMING)})
        for mem, ep, m in sink.epochs
        if mem == member
    ]


def assert_same(a: Curve, b: Curve, what: str = "") -> None:
    """The same epochs and metrics with the same values (NaN equals NaN)."""
    assert [ep for ep, _ in a] == [ep for ep, _ in b], what
    for (ep, ma), (_, mb) in zip(a, b, strict=True):
        assert ma.keys() == mb.keys(), f"{what} epoch {ep}: {sorted(ma.keys() ^ mb.keys())}"
        for k in ma:
            same = ma[k] == mb[k] or (math.isnan(ma[k]) and math.isnan(mb[k]))
            assert same, f"{what} epoch {ep} {k}: {ma[k]} != {mb[k]}"


def assert_pack_equals_solo(cfgs: list[RunConfig]) -> MemorySink:
    """Train ``cfgs`` as one pack, then each alone: every member's curve is its solo curve.
    Returns the pack's sink."""
    pack = MemorySink()
    train_pack(cfgs, pack)
    for member, cfg in enumerate(cfgs):
        solo = MemorySink()
        train_pack([cfg], solo)
        assert_same(curves(pack, member), curves(solo, 0), f"member {member}")
    return pack


def assert_same_state(mine: Any, theirs: Any, where: str) -> None:
    """Nested dicts, lists and tensors equal bit for bit (NaN where NaN), e.g. member_state()s."""
    if isinstance(theirs, dict):
        assert mine.keys() == theirs.keys(), where
        for k in theirs:
            assert_same_state(mine[k], theirs[k], f"{where}/{k}")
    elif isinstance(theirs, list | tuple):
        assert len(mine) == len(theirs), where
        for i, (m, t) in enumerate(zip(mine, theirs, strict=True)):
            assert_same_state(m, t, f"{where}[{i}]")
    elif torch.is_tensor(theirs):
        assert mine.shape == theirs.shape and mine.dtype == theirs.dtype, where
        assert ((mine == theirs) | (mine.isnan() & theirs.isnan())).all(), where
    else:
        assert mine == theirs, where


def assert_stats_equal_solos(got: list[Any], solos: list[Any], b: Any, record: bool, where: str) -> None:
    """``got``, a pack's PackAgent.update(b, record) statistics, against one update of each member's
    solo agent on its rows of ``b``: every member's statistics bit for bit its solo's."""
    for s, solo in enumerate(solos):
        want = {
            k: v[0] for _, _, st in solo.update(b.rows(s, s + 1, solo.pairs), record) for k, v in st.items()
        }
        mine = {k: v[s - a] for a, e, st in got if a <= s < e for k, v in st.items()}
        assert_same_state(mine, want, f"member {s} {where}")
