"""The kept heap: glibc stops handing an update's freed blocks back, so they fault in no more."""

from __future__ import annotations

import platform
import subprocess
import sys

import pytest
from lab_fixtures import tiny

from roboaux_lab.train import heap, loop
from roboaux_lab.train.sink import MemorySink

pytestmark = pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's mallopt")

# a 40 MB tensor made and freed 20 times: above glibc's largest dynamic mmap threshold (32 MB),
# so under its defaults every one is a fresh mapping (~10,000 page faults each); below the kept
# heap's threshold, so it is mostly the same heap block. Prints the faults of the 20.
PROBE = """
import resource, sys, torch
from roboaux_lab.train.heap import keep_heap
if sys.argv[1] == "kept":
    assert keep_heap()
for _ in range(3):
    torch.ones(10 << 20)
f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    torch.ones(10 << 20)
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
"""


def _faults(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True)
    return int(out.stdout.split()[-1])


def test_kept_heap_reuses_freed_blocks_that_glibc_defaults_fault_in_again() -> None:
    default, kept = _faults("default"), _faults("kept")
    assert default > 20 * 5000, default
    # mostly 0 after the warm-up; a few of the 20 can still land on fresh pages (seen: up to 6)
    assert kept < default / 2, (default, kept)


def test_keep_heap_is_set_once_and_reports_it() -> None:
    assert heap.keep_heap() is True
    assert heap.keep_heap() is True  # idempotent


def test_the_trainer_keeps_the_heap(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []
    monkeypatch.setattr(loop, "keep_heap", lambda: bool(calls.append(1)) or True)
    loop.PackTrainer([tiny()], MemorySink())
    assert calls == [1]
