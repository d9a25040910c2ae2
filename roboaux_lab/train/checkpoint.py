"""Per-member checkpoints, written atomically at the end of every epoch.

A member's folder holds ``ckpt.pt`` (networks, targets, optimisers, normaliser, noise, RNG and env
states, counters, episode history: everything but the replay) and ``replay/*.bin``, append-only
files of the transitions in the order they were stored. Each epoch appends only its new rows
before ``ckpt.pt`` is replaced; the checkpoint records how many rows are valid, so rows appended
by an epoch that crashed before its checkpoint are cut off on resume.

When more rows arrived than the ring holds (an epoch longer than the replay), the files are
written anew as the next *generation* (``obs.g1.bin``, ...) beside the old ones, and the old
generation is deleted only once the new ``ckpt.pt`` is in place: a crash in between resumes from
the previous checkpoint and the files it names.
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import torch

from roboaux_lab.agent.replay import PackReplay

CKPT = "ckpt.pt"
_TRANSITION_FIELDS = ("obs", "act", "rew", "term", "trunc", "fidx", "episode")


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be read; the message names the file."""


def checkpoint_path(workdir: Path) -> Path:
    return workdir / CKPT


def has_checkpoint(workdir: Path) -> bool:
    return checkpoint_path(workdir).exists()


def save_member(workdir: Path, state: dict[str, Any], replay: PackReplay, s: int) -> Path:
    workdir.mkdir(parents=True, exist_ok=True)
    state["replay_saved"] = _append_replay(workdir / "replay", replay, s, state["replay_saved"])
    path = checkpoint_path(workdir)
    tmp = path.with_suffix(".tmp")
    with tmp.open("wb") as fh:
        torch.save(state, fh, pickle_protocol=pickle.HIGHEST_PROTOCOL)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    _drop_other_generations(workdir / "replay", state["replay_saved"])
    return path


def load_member(workdir: Path) -> dict[str, Any]:
    path = checkpoint_path(workdir)
    try:
        state = torch.load(path, weights_only=False)
        state["replay_saved"]
    except FileNotFoundError:
        raise CheckpointError(f"no checkpoint at {path}") from None
    except Exception as e:
        raise CheckpointError(f"corrupt checkpoint {path}: {type(e).__name__}: {e}".splitlines()[0]) from None
    return state


def _rows(arr: np.ndarray, s: int, lo: int, hi: int, capacity: int) -> list[np.ndarray]:
    """Logical rows [lo, hi) of member s as at most two views of the ring (no copies)."""
    a, b = lo % capacity, hi % capacity
    if hi - lo <= 0:
        return []
    if hi - lo > capacity:  # more new rows than the ring holds: only the newest survive
        return _rows(arr, s, hi - capacity, hi, capacity)
    return [arr[s, a:b]] if a < b else [arr[s, a:], arr[s, :b]]


_GROUPS = (("", _TRANSITION_FIELDS, "count"), ("final_", ("final_obs",), "final_count"))


def _file(folder: Path, name: str, gen: int) -> Path:
    """A field's file in generation ``gen`` (0: the plain name, as before generations existed)."""
    return folder / (f"{name}.bin" if gen == 0 else f"{name}.g{gen}.bin")


def _append_replay(folder: Path, replay: PackReplay, s: int, saved: dict[str, int]) -> dict[str, int]:
    """Append the rows stored since ``saved``; returns the new ``replay_saved`` record.

    A file holds the newest ``rows`` logical rows, ending at ``count``. Normally that is every row
    since the start; only if more rows arrived than the ring holds (an epoch longer than the
    replay) are the ring's contents written as a new generation of files.
    """
    folder.mkdir(parents=True, exist_ok=True)
    out = {}
    for kind, names, count_attr in _GROUPS:
        lo, hi = saved[count_attr], int(getattr(replay, count_attr)[s])
        rows, gen = saved.get(f"{kind}rows", lo), saved.get(f"{kind}gen", 0)
        if hi - lo > replay.capacity:
            gen += 1
            for name in names:  # a stale file of this generation (an earlier crash) starts over
                _file(folder, name, gen).unlink(missing_ok=True)
            lo, rows = hi - replay.capacity, 0
        for name in names:
            _append(_file(folder, name, gen), _rows(getattr(replay, name), s, lo, hi, replay.capacity))
        out[count_attr], out[f"{kind}rows"], out[f"{kind}gen"] = hi, rows + hi - lo, gen
    return out


def _drop_other_generations(folder: Path, saved: dict[str, int]) -> None:
    """Delete replay files that the committed checkpoint does not name (older generations)."""
    keep = {_file(folder, n, saved.get(f"{kind}gen", 0)).name for kind, names, _ in _GROUPS for n in names}
    for f in folder.glob("*.bin"):
        if f.name not in keep:
            f.unlink(missing_ok=True)


def _append(path: Path, chunks: list[np.ndarray]) -> None:
    with path.open("ab") as fh:
        for chunk in chunks:
            chunk.tofile(fh)  # straight from the array's memory: no second copy
        fh.flush()
        os.fsync(fh.fileno())


def load_replay(workdir: Path, replay: PackReplay, s: int, saved: dict[str, int]) -> None:
    """Refill member s's ring from its files, trusting only the rows the checkpoint counted."""
    folder = workdir / "replay"
    for kind, names, count_attr in _GROUPS:
        count, gen = saved[count_attr], saved.get(f"{kind}gen", 0)
        for name in names:
            path = _file(folder, name, gen)
            rows = saved.get(f"{kind}rows", count)
            _load_rows(path, getattr(replay, name), s, count, rows, replay.capacity)
    replay.count[s], replay.final_count[s] = saved["count"], saved["final_count"]


def _load_rows(path: Path, target: np.ndarray, s: int, count: int, rows: int, capacity: int) -> None:
    """The file holds logical rows [count - rows, count); the ring gets the newest of them."""
    row_bytes = target[s, 0].nbytes
    size = path.stat().st_size if path.exists() else 0
    if size < rows * row_bytes:
        raise CheckpointError(
            f"replay file {path} holds {size // max(row_bytes, 1)} rows, the checkpoint needs {rows}"
        )
    if size > rows * row_bytes:
        with path.open("r+b") as fh:  # rows of an epoch that crashed before its checkpoint
            fh.truncate(rows * row_bytes)
    keep = min(rows, capacity)
    with path.open("rb") as fh:
        fh.seek((rows - keep) * row_bytes)
        for view in _rows(target, s, count - keep, count, capacity):  # straight into the ring
            if fh.readinto(view.data.cast("B")) != view.nbytes:
                raise CheckpointError(f"replay file {path} ended early")
