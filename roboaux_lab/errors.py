"""The lab's bad-input errors: the CLI reports each as one line, never a traceback."""

from __future__ import annotations

from roboaux_lab.agent.envs import EnvError
from roboaux_lab.config import ConfigError
from roboaux_lab.registry import UnknownNameError
from roboaux_lab.train.checkpoint import CheckpointError
from roboaux_lab.train.loop import PackError


def _store_errors() -> tuple[type[Exception], ...]:
    try:
        from roboaux_lab.db import errors as db_errors
    except ImportError:  # the store is optional for the trainer
        return ()
    return tuple(getattr(db_errors, n) for n in getattr(db_errors, "__all__", ()))


KNOWN_ERRORS: tuple[type[Exception], ...] = (
    ConfigError, EnvError, UnknownNameError, CheckpointError, PackError, *_store_errors(),
)
