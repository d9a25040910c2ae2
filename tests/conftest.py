"""Root fixtures; tiny configs live in lab_fixtures (a unique module name: tests/db has its own
conftest, and a bare ``import conftest`` would pick whichever came first)."""

from __future__ import annotations

import os

import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)
