"""The lab's bad-input errors: the CLI reports each as one line, never a traceback.

The list names classes by module, and :func:`known_errors` looks only at modules already
imported: an error can only come from a loaded module, and ``roboaux report`` must not pull in
torch just to learn what the trainer's errors are.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import Any, TypeVar

import typer
from rich.console import Console
from rich.markup import escape

_ERRORS: tuple[tuple[str, str], ...] = (
    ("roboaux_lab.config", "ConfigError"),
    ("roboaux_lab.registry", "UnknownNameError"),
    ("roboaux_lab.env_ids", "EnvError"),  # the same class as roboaux_lab.agent.envs.EnvError
    ("roboaux_lab.agent.kernels", "KernelError"),  # ROBOAUX_KERNELS set to neither c nor torch
    ("roboaux_lab.train.checkpoint", "CheckpointError"),
    ("roboaux_lab.train.errors", "PackError"),
    ("roboaux_lab.studies.errors", "StudyError"),
    ("roboaux_lab.runner.errors", "RunnerError"),
    ("roboaux_lab.tune.errors", "TuneError"),
    ("roboaux_lab.db.errors", "StoreError"),  # a missing database or study, a schema to migrate
    ("roboaux_lab.reports.errors", "ReportError"),
)


def known_errors() -> tuple[type[Exception], ...]:
    found = []
    for module, name in _ERRORS:
        mod = sys.modules.get(module)
        cls = getattr(mod, name, None) if mod is not None else None
        if isinstance(cls, type) and issubclass(cls, Exception):
            found.append(cls)
    return tuple(found)


err = Console(stderr=True)
F = TypeVar("F", bound=Callable[..., Any])


def clean_errors(fn: F) -> F:
    """Turn the lab's known error types into one red line and a non-zero exit, no traceback."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except Exception as e:
            if not isinstance(e, known_errors()):
                raise
            err.print(f"[bold red]error:[/] {escape(str(e))}", highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            err.print("[yellow]interrupted[/]: the last checkpoint is kept; run the same command to resume")
            raise typer.Exit(130) from None

    return wrapper  # type: ignore[return-value]
