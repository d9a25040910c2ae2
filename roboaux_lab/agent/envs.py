"""Gymnasium environments: creation with a clear error, action scaling, exact state capture.

A checkpoint at the end of an epoch falls mid-episode, so resuming exactly needs the simulator
state: for MuJoCo envs the full integration state (qpos, qvel, act, warm-start, time: enough for
bit-identical stepping), for others the unwrapped env's attributes; plus the env's RNG and the
wrappers' step counters (TimeLimit).
"""

from __future__ import annotations

import pickle
import warnings
from typing import Any

import gymnasium as gym
import numpy as np

from roboaux_lab.env_ids import THESIS_ENVS, EnvError, env_spec
from roboaux_lab.quiet import quiet_fds

__all__ = ["THESIS_ENVS", "EnvError", "make_env"]


def make_env(env_id: str, kwargs: dict[str, Any] | None = None, **extra: Any) -> gym.Env[Any, Any]:
    spec = env_spec(env_id)
    with warnings.catch_warnings(), quiet_fds():
        warnings.simplefilter("ignore")
        try:
            # the passive checker costs time every step and holds state a resumed env lacks
            env = gym.make(spec, disable_env_checker=True, **(kwargs or {}), **extra)
        except Exception as e:
            raise EnvError(f"cannot make env {env_id!r}: {e}".splitlines()[0]) from None
    if not isinstance(env.action_space, gym.spaces.Box):
        raise EnvError(f"env {env_id!r} has a {type(env.action_space).__name__} action space; DDPG needs Box")
    if not isinstance(env.observation_space, gym.spaces.Box) or len(env.observation_space.shape) != 1:
        raise EnvError(f"env {env_id!r} needs a flat Box observation space")
    return env


def env_dims(env: gym.Env[Any, Any]) -> tuple[int, int]:
    obs_space, act_space = env.observation_space, env.action_space
    assert obs_space.shape is not None and act_space.shape is not None
    return int(obs_space.shape[0]), int(act_space.shape[0])


def action_scaler(env: gym.Env[Any, Any]) -> tuple[np.ndarray, np.ndarray]:
    """(centre, half_range): env action = centre + half_range * a for a in [-1, 1].

    For the symmetric MuJoCo boxes this is the code's max_action * a (0.4 for the Humanoids).
    """
    space = env.action_space
    assert isinstance(space, gym.spaces.Box)
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    return (high + low) / 2, (high - low) / 2


def _wrappers(env: gym.Env[Any, Any]) -> list[Any]:
    out, w = [], env
    while isinstance(w, gym.Wrapper):
        out.append(w)
        w = w.env
    return out


_WRAPPER_FIELDS = ("_elapsed_steps", "_has_reset")


def get_env_state(env: gym.Env[Any, Any]) -> dict[str, Any]:
    u = env.unwrapped
    state: dict[str, Any] = {
        "wrappers": [{k: getattr(w, k) for k in _WRAPPER_FIELDS if hasattr(w, k)} for w in _wrappers(env)],
        "np_random": u.np_random.bit_generator.state,
    }
    if hasattr(u, "model") and hasattr(u, "data"):
        import mujoco

        sig = mujoco.mjtState.mjSTATE_INTEGRATION
        buf = np.empty(mujoco.mj_stateSize(u.model, sig))
        mujoco.mj_getState(u.model, u.data, buf, sig)
        state["mujoco"] = buf
    else:
        skip = {"np_random", "_np_random"}
        state["attrs"] = pickle.dumps({k: v for k, v in vars(u).items() if k not in skip})
    return state


def set_env_state(env: gym.Env[Any, Any], state: dict[str, Any]) -> None:
    u: Any = env.unwrapped  # a MujocoEnv has model and data; gym.Env does not declare them
    for w, fields in zip(_wrappers(env), state["wrappers"], strict=True):
        for k, v in fields.items():
            setattr(w, k, v)
    u.np_random.bit_generator.state = state["np_random"]
    if "mujoco" in state:
        import mujoco

        mujoco.mj_setState(u.model, u.data, state["mujoco"], mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(u.model, u.data)
    else:
        vars(u).update(pickle.loads(state["attrs"]))
