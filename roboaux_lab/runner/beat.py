"""A worker's heartbeat: a daemon thread stamping its running attempts in the store, fenced by
their lease tokens (an attempt reaped, or held by another claim, is reported gone)."""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping

from roboaux_lab.db import RunStore


class Heartbeat:
    """A daemon thread stamping the running attempts every ``interval`` seconds."""

    def __init__(
        self,
        store: RunStore,
        ids: Callable[[], list[int]],
        interval: float,
        on_gone: Callable[[list[int]], None],
        tokens: Mapping[int, str] | None = None,
    ) -> None:
        self.store, self.ids, self.interval, self.on_gone = store, ids, interval, on_gone
        self.tokens = tokens
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="heartbeat", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def _loop(self) -> None:
        while not self._stop.wait(self.interval):
            ids = self.ids()
            try:
                gone = self.store.heartbeat(ids, self.tokens) if ids else []
            except Exception:  # a busy database: the next beat tries again
                continue
            if gone:
                self.on_gone(gone)
