"""Figure 3: the four environments, rendered by MuJoCo's offscreen renderer (EGL, no display).

``MUJOCO_GL`` defaults to ``egl`` here (a value you set yourself wins); it must be set before
MuJoCo is first imported, so call :func:`render_env` before anything else imports mujoco.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from roboaux_lab.quiet import quiet_fds
from roboaux_lab.reports.errors import ReportError
from roboaux_lab.reports.roles import THESIS_ENVS

EGL_PACKAGES = "libegl1 libegl-mesa0 libgl1-mesa-dri"
WIDTH, HEIGHT = 480, 360


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return f"{type(e).__name__}: {text.splitlines()[0]}" if text else type(e).__name__


def render_env(env_id: str, *, width: int = WIDTH, height: int = HEIGHT, seed: int = 0) -> np.ndarray:
    """One RGB frame (height, width, 3) of ``env_id`` after ``reset(seed=seed)``.

    Raises:
        ReportError: If the env cannot be made, or if rendering fails (the message names the Debian
            packages MuJoCo's EGL backend needs).
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    import gymnasium as gym

    try:
        with quiet_fds():  # MuJoCo 4's harmless 'settotalmass' line per env
            env = gym.make(env_id, render_mode="rgb_array", width=width, height=height)
    except Exception as e:
        raise ReportError(f"cannot make env {env_id!r}: {_first_line(e)}") from None
    try:
        env.reset(seed=seed)
        frame = env.render()
    except Exception as e:
        gl = os.environ.get("MUJOCO_GL")
        raise ReportError(
            f"MuJoCo's offscreen renderer failed for {env_id} (MUJOCO_GL={gl}; {_first_line(e)}): "
            f"it needs the EGL libraries, on Debian/Ubuntu: apt-get install -y {EGL_PACKAGES}"
        ) from None
    finally:
        env.close()
    if not isinstance(frame, np.ndarray) or frame.ndim != 3:
        raise ReportError(f"{env_id} rendered no RGB frame (got {type(frame).__name__})")
    return frame


def render_envs(env_ids: Sequence[str] = THESIS_ENVS, **kw: int) -> dict[str, np.ndarray]:
    """:func:`render_env` for each id, in order."""
    return {e: render_env(e, **kw) for e in env_ids}


def figure3(images: Mapping[str, np.ndarray]) -> Figure:
    """Figure 3: the renders side by side, titled with their env ids (the thesis: Ant, Cheetah, ...)."""
    n = len(images)
    fig = Figure(figsize=(3.4 * n, 3.0), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, n, squeeze=False)).ravel()
    for ax, (env_id, img) in zip(axes, images.items(), strict=True):
        ax.imshow(img)
        ax.set_title(env_id, fontsize=11)
        ax.axis("off")
    return fig
