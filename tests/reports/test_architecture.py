"""Figures 1-3: the schematics use the real networks' layer sizes; the renders come from MuJoCo."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from roboaux_lab.agent.networks import init_actor, init_critic
from roboaux_lab.config import NetConfig
from roboaux_lab.losses.base import HeadShape
from roboaux_lab.losses.predict import Predict
from roboaux_lab.reports import architecture as arch
from roboaux_lab.reports import render


def kernels(params: dict[str, torch.Tensor]) -> list[tuple[int, int]]:
    """(fan_in, fan_out) of each dense kernel, in order (tensors are (members, in, out))."""
    return [tuple(v.shape[1:]) for k, v in params.items() if k.endswith(".w")]  # type: ignore[misc]


def chain(layers: list[arch.Layer]) -> list[tuple[int, int]]:
    """The kernels a schematic implies: layer i -> i+1, skipping into (not out of) a concat."""
    out, prev = [], layers[0].units
    for layer in layers[1:]:
        if layer.op.startswith("concat"):
            prev = layer.units
            continue
        out.append((prev, layer.units))
        prev = layer.units
    return out


@pytest.mark.parametrize(("width", "depth"), [(64, 2), (32, 3)])
def test_layer_sizes_match_the_real_networks(width: int, depth: int) -> None:
    sizes = arch.NetSizes("X", obs_dim=11, act_dim=3, width=width, depth=depth)
    net, gens = NetConfig(width=width, depth=depth), [torch.Generator().manual_seed(0)]
    assert chain(sizes.actor()) == kernels(init_actor(11, 3, net, gens))
    assert chain(sizes.critic()) == kernels(init_critic(11, 3, net, gens))
    head = Predict().init_head(HeadShape(width, 3, 11, width, True), gens)
    assert head is not None
    assert chain(sizes.predictor())[depth:] == kernels(head)  # after the shared representation


def units_drawn(fig) -> list[int]:
    """The unit counts written in the layer boxes, left to right (actor before critic)."""
    return [int(t.get_text()) for ax in fig.axes for t in ax.texts if t.get_text().isdigit()]


def test_figures_1_and_2_show_the_env_sizes() -> None:
    sizes = arch.net_sizes("HalfCheetah-v5")  # 17 obs, 6 actions, from gymnasium's spaces
    assert (sizes.obs_dim, sizes.act_dim, sizes.width, sizes.depth) == (17, 6, 64, 2)
    fig1 = arch.figure1(sizes)
    assert units_drawn(fig1) == [17, 64, 64, 70, 64, 17]  # s -> g1 -> z -> [z, a] -> h -> s'
    assert "obs 17, action 6, width 64, depth 2" in fig1.axes[0].get_title()
    fig2 = arch.figure2(sizes)
    assert units_drawn(fig2) == [17, 64, 64, 6, 17, 64, 64, 70, 64, 1]  # actor, then critic
    texts = {t.get_text() for t in fig2.axes[0].texts}
    assert {"actor", "critic", "auxiliary losses", "$z_a$", "$z_c$", "$Q(s,a)$"} <= texts
    with pytest.raises(arch.ReportError, match="cannot make env 'Nope-v0'"):
        arch.net_sizes("Nope-v0")


@pytest.mark.mujoco
def test_figure3_renders_offscreen() -> None:
    img = render.render_env("HalfCheetah-v5", width=64, height=48)
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8 and img.std() > 0
    fig = render.figure3({"HalfCheetah-v5": img})
    assert [ax.get_title() for ax in fig.axes] == ["HalfCheetah-v5"]


def test_a_missing_egl_names_the_packages(monkeypatch: pytest.MonkeyPatch) -> None:
    import gymnasium as gym

    class NoGL:
        def reset(self, seed: int) -> None: ...
        def render(self) -> None:
            raise AttributeError("'NoneType' object has no attribute 'eglQueryString'")

        def close(self) -> None: ...

    monkeypatch.setattr(gym, "make", lambda *a, **k: NoGL())
    with pytest.raises(render.ReportError, match="apt-get install -y libegl1 libegl-mesa0 libgl1-mesa-dri"):
        render.render_env("Ant-v5")
