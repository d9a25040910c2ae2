"""The submitter's slot bookkeeping on a fake Dask client: how many slots it keeps, that each is
submitted impure with no Dask retries, when failing slots stop the run, a declining batch slot,
and a scheduler that went away."""

from __future__ import annotations

from typing import Any

import pytest

from roboaux_lab.runner import RunOptions
from roboaux_lab.runner.errors import RunnerError
from roboaux_lab.runner.executors import RemoteOptions
from roboaux_lab.runner.executors.dask_run import EARLY_EXITS, _Slots
from roboaux_lab.runner.executors.task import SlotExit, WorkerSlot


class Future:
    def __init__(self) -> None:
        self.value: SlotExit | Exception | None = None

    def done(self) -> bool:
        return self.value is not None

    def result(self) -> SlotExit:
        if isinstance(self.value, Exception):
            raise self.value
        assert self.value is not None
        return self.value


class Client:
    status = "running"

    def __init__(self) -> None:
        self.submitted: list[tuple[Future, dict[str, Any]]] = []

    def submit(self, fn: Any, slot: WorkerSlot, **kw: Any) -> Future:
        f = Future()
        self.submitted.append((f, kw))
        return f


def _slots(workers: int = 3) -> tuple[_Slots, Client]:
    client = Client()
    slots = _Slots(
        client,
        WorkerSlot(("worker",), "stop"),
        RunOptions(workers=workers),
        RemoteOptions(scheduler="tcp://h:1", connect_timeout_s=0.0),
        None,  # type: ignore[arg-type]  # the watch: not used here
        {},
        "tcp://h:1",
    )
    return slots, client


def test_slots_are_topped_up_to_the_runnable_packs_and_the_worker_count() -> None:
    slots, client = _slots(workers=3)
    slots._top_up(runnable=5)
    assert len(client.submitted) == 3
    keys = {kw["key"] for _, kw in client.submitted}
    assert len(keys) == 3 and all(kw["pure"] is False and kw["retries"] == 0 for _, kw in client.submitted)
    slots._top_up(runnable=5)
    assert len(client.submitted) == 3  # all three are live
    client.submitted[0][0].value = SlotExit("h", 1, 0, "idle")
    slots._collect()
    slots._top_up(runnable=1)  # the two just started count as about to claim that pack
    assert len(client.submitted) == 3
    slots.futures = {f: 0.0 for f in slots.futures}  # ...until they are older than STARTING_S
    slots._top_up(runnable=3)
    assert len(client.submitted) == 4


def test_slots_failing_in_a_row_stop_the_run_with_the_last_line() -> None:
    slots, client = _slots()
    slots._top_up(runnable=3)
    for i, (f, _) in enumerate(client.submitted):
        f.value = SlotExit("node7", 100 + i, 1, "starting\nStoreError: no database at /x\n")
    with pytest.raises(RunnerError, match=f"{EARLY_EXITS} worker slots in a row failed") as info:
        slots._collect()
    assert "roboaux worker on node7 exited with code 1: StoreError: no database at /x" in str(info.value)


def test_stopped_slots_and_task_errors() -> None:
    slots, client = _slots()
    slots._top_up(runnable=3)
    (a, _), (b, _), _ = client.submitted
    a.value = SlotExit("h", 1, -15, "", stopped=True)  # told to stop: not a failure
    b.value = RuntimeError("KilledWorker")
    slots._collect()
    assert slots.early_exits == 1 and "KilledWorker" in (slots.last_exit.tail if slots.last_exit else "")


def test_a_declining_slot_holds_new_slots_back() -> None:
    slots, client = _slots()
    slots._top_up(runnable=3)
    client.submitted[0][0].value = SlotExit("h", None, None, "only 12 s left", declined=True)
    slots._collect()
    assert slots.early_exits == 0
    slots.futures = {f: 0.0 for f in slots.futures}
    slots._top_up(runnable=3)
    assert len(client.submitted) == 3  # held: the batch job's replacement takes the slot


def test_a_client_that_stays_disconnected_is_a_lost_scheduler() -> None:
    slots, client = _slots()
    slots._check_client()
    client.status = "closed"
    slots._check_client()  # first sight: it may reconnect
    with pytest.raises(RunnerError, match=r"lost the Dask scheduler at tcp://h:1 \(the client is closed\)"):
        slots._check_client()
