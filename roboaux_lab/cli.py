"""The ``roboaux`` entry point (pyproject's ``roboaux_lab.cli:app``); the commands live in
:mod:`roboaux_lab.commands`."""

from __future__ import annotations

from roboaux_lab.commands.app import app, main
from roboaux_lab.commands.errors import clean_errors, err

__all__ = ["app", "clean_errors", "err", "main"]
