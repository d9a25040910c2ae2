"""Root fixtures; tiny configs live in lab_fixtures (a unique module name: tests/db has its own
conftest, and a bare ``import conftest`` would pick whichever came first)."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)


@pytest.fixture(params=["c", "torch"])
def kernel_path(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    """Runs a test on the fused C kernels and on the torch fallback (roboaux_lab.agent.kernels)."""
    from roboaux_lab.agent import kernels

    monkeypatch.setenv(kernels.ENV_SWITCH, request.param)
    kernels.reset()
    if request.param == "c" and kernels.library() is None:
        pytest.skip("no C compiler: the kernels cannot be built here")
    yield request.param
    kernels.reset()


GRADIENT_PATHS = [("manual", "c"), ("manual", "torch"), ("autograd", "c"), ("autograd", "torch")]


@pytest.fixture(params=GRADIENT_PATHS, ids=[f"{b}-{k}" for b, k in GRADIENT_PATHS])
def gradient_path(request: pytest.FixtureRequest) -> Iterator[str]:
    """Runs a test on every gradient path: ddpg.backprop (the value given) x ROBOAUX_KERNELS
    (the fused C kernels, or the torch ops). Its own patch: a test's monkeypatch.undo() keeps it."""
    from roboaux_lab.agent import kernels

    backprop, ops = request.param
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(kernels.ENV_SWITCH, ops)
        kernels.reset()
        if ops == "c" and kernels.library() is None:
            pytest.skip("no C compiler: the kernels cannot be built here")
        yield backprop
    kernels.reset()


@pytest.fixture
def cluster() -> Iterator[object]:
    """A Dask LocalCluster of 2 single-threaded worker processes on 127.0.0.1 (its dashboard on a
    free port), closed after the test."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address="127.0.0.1:0"
    ) as c:
        yield c
