"""Figures 1 and 2: the state-prediction autoencoder and the DDPG + aux-losses networks, to scale.

The layer sizes are those the trainer really builds (``roboaux_lab/agent/networks.py`` and
``roboaux_lab/losses/predict.py``), rebuilt here from the config (``net.width``, ``net.depth``) and
the env's spaces (gymnasium, no torch):

- representation g: (Dense(width) -> LN -> ReLU) x depth; z is the last block's output;
- actor: mu(s) = tanh(Dense_act(z_a));
- critic: Q = Dense_1(ReLU(LN(Dense_width([z_c, a])))) (the action enters after g);
- predictor: s'^ = Dense_obs(ReLU(LN(Dense_width([z, a])))).

``tests/reports/test_architecture.py`` checks these lists against the real parameter shapes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch, Polygon

from roboaux_lab.reports.errors import ReportError
from roboaux_lab.reports.palette import FIXED

DEFAULT_ENV = "Humanoid-v5"
AUX_COLOUR = "#f3e8ff"
REPR_COLOUR = "#dbe9f6"
HEAD_COLOUR = "#fde9d9"
IO_COLOUR = "#eeeeee"


@dataclass(frozen=True, slots=True)
class Layer:
    """One layer of a schematic: its symbol, its number of units and what it computes."""

    name: str
    units: int
    op: str
    colour: str = REPR_COLOUR


@dataclass(frozen=True, slots=True)
class NetSizes:
    env: str
    obs_dim: int
    act_dim: int
    width: int
    depth: int
    layer_norm: bool = True

    def _block(self) -> str:
        return "Dense+LN+ReLU" if self.layer_norm else "Dense+ReLU"

    def representation(self, z: str) -> list[Layer]:
        """The representation g: depth blocks of width units, the last one's output named ``z``."""
        return [
            Layer(f"$g_{i + 1}$" if i < self.depth - 1 else z, self.width, self._block())
            for i in range(self.depth)
        ]

    def actor(self) -> list[Layer]:
        return [
            Layer("$s$", self.obs_dim, "observation", IO_COLOUR),
            *self.representation("$z_a$"),
            Layer(r"$\mu(s)$", self.act_dim, "Dense+tanh", HEAD_COLOUR),
        ]

    def critic(self) -> list[Layer]:
        return [
            Layer("$s$", self.obs_dim, "observation", IO_COLOUR),
            *self.representation("$z_c$"),
            Layer("$[z_c, a]$", self.width + self.act_dim, f"concat a ({self.act_dim})", IO_COLOUR),
            Layer("$h$", self.width, self._block(), HEAD_COLOUR),
            Layer("$Q(s,a)$", 1, "Dense (linear)", HEAD_COLOUR),
        ]

    def predictor(self) -> list[Layer]:
        """The state-prediction "autoencoder": s_t -> g -> z_t, [z_t, a_t] -> h -> s'_{t+1}."""
        return [
            Layer("$s_t$", self.obs_dim, "observation", IO_COLOUR),
            *self.representation("$z_t$"),
            Layer("$[z_t, a_t]$", self.width + self.act_dim, f"concat $a_t$ ({self.act_dim})", IO_COLOUR),
            Layer("$h$", self.width, self._block(), AUX_COLOUR),
            Layer(r"$\hat{s}_{t+1}$", self.obs_dim, "Dense (linear)", AUX_COLOUR),
        ]


def env_dims(env_id: str, kwargs: Mapping[str, Any] | None = None) -> tuple[int, int]:
    """(obs_dim, act_dim) of a gymnasium env, from its spaces (no stepping, no rendering)."""
    import gymnasium as gym

    try:
        env = gym.make(env_id, **dict(kwargs or {}))
    except Exception as e:  # gymnasium raises several types for unknown ids / missing deps
        raise ReportError(
            f"cannot make env {env_id!r}: {str(e).splitlines()[0] if str(e) else type(e).__name__}"
        ) from None
    try:
        obs, act = env.observation_space.shape, env.action_space.shape
    finally:
        env.close()
    if not obs or not act:
        raise ReportError(f"env {env_id!r} needs Box observation and action spaces")
    return int(math.prod(obs)), int(math.prod(act))


def net_sizes(
    env_id: str = DEFAULT_ENV,
    width: int = 64,
    depth: int = 2,
    layer_norm: bool = True,
    kwargs: Mapping[str, Any] | None = None,
) -> NetSizes:
    obs, act = env_dims(env_id, kwargs)
    return NetSizes(env_id, obs, act, width, depth, layer_norm)


# --- drawing -------------------------------------------------------------------------------------


def _height(units: int, biggest: int, full: float) -> float:
    return 0.25 + (full - 0.25) * math.sqrt(units / biggest)


def draw_layers(
    ax: Axes,
    layers: Sequence[Layer],
    *,
    x0: float,
    y: float,
    dx: float,
    biggest: int,
    full: float = 3.0,
    funnel: bool = True,
) -> list[tuple[float, float, float]]:
    """Draw layers left to right as bars whose height grows with sqrt(units); return (x, y, h) of each."""
    w = 0.42
    out: list[tuple[float, float, float]] = []
    for i, layer in enumerate(layers):
        x, h = x0 + i * dx, _height(layer.units, biggest, full)
        ax.add_patch(
            FancyBboxPatch(
                (x - w / 2, y - h / 2),
                w,
                h,
                boxstyle="round,pad=0.02,rounding_size=0.08",
                fc=layer.colour,
                ec="0.3",
                lw=1.0,
                zorder=3,
            )
        )
        ax.text(x, y, str(layer.units), ha="center", va="center", fontsize=9, weight="bold", zorder=4)
        ax.text(x, y + h / 2 + 0.12, layer.name, ha="center", va="bottom", fontsize=10, zorder=4)
        ax.text(x, y - h / 2 - 0.12, layer.op, ha="center", va="top", fontsize=7.5, color="0.3", zorder=4)
        if out and funnel:
            px, py, ph = out[-1]
            ax.add_patch(
                Polygon(
                    [
                        (px + w / 2, py - ph / 2),
                        (px + w / 2, py + ph / 2),
                        (x - w / 2, y + h / 2),
                        (x - w / 2, y - h / 2),
                    ],
                    closed=True,
                    fc="0.85",
                    ec="none",
                    zorder=1,
                )
            )
        out.append((x, y, h))
    return out


def _arrow(ax: Axes, a: tuple[float, float], b: tuple[float, float], colour: str = "0.25", **kw: Any) -> None:
    ax.add_patch(
        FancyArrowPatch(a, b, arrowstyle="-|>", mutation_scale=12, color=colour, lw=1.2, zorder=2, **kw)
    )


def _canvas(
    figsize: tuple[float, float], xlim: tuple[float, float], ylim: tuple[float, float]
) -> tuple[Figure, Axes]:
    fig = Figure(figsize=figsize, layout="constrained")
    ax = fig.subplots()
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal")
    ax.axis("off")
    return fig, ax


def figure1(sizes: NetSizes) -> Figure:
    """Figure 1: the state-prediction network as an "hourglass" autoencoder, to scale."""
    layers = sizes.predictor()
    biggest = max(layer.units for layer in layers)
    n = len(layers)
    fig, ax = _canvas((1.55 * n + 1.0, 5.0), (-0.8, 1.55 * (n - 1) + 0.8), (-2.6, 2.6))
    pos = draw_layers(ax, layers, x0=0.0, y=0.0, dx=1.55, biggest=biggest)
    enc = [p for p, layer in zip(pos, layers, strict=True) if layer.colour == REPR_COLOUR]
    ax.annotate(
        "",
        xy=(enc[-1][0] + 0.2, -2.2),
        xytext=(pos[0][0] - 0.2, -2.2),
        arrowprops=dict(arrowstyle="-", color="0.4"),
    )
    ax.text(
        (pos[0][0] + enc[-1][0]) / 2,
        -2.3,
        "encoder: the representation g (shared with the RL loss)",
        ha="center",
        va="top",
        fontsize=8.5,
        color="0.3",
    )
    ax.annotate(
        "",
        xy=(pos[-1][0] + 0.2, -2.2),
        xytext=(pos[-3][0] - 0.2, -2.2),
        arrowprops=dict(arrowstyle="-", color="0.4"),
    )
    ax.text(
        (pos[-3][0] + pos[-1][0]) / 2,
        -2.3,
        "decoder: the prediction head",
        ha="center",
        va="top",
        fontsize=8.5,
        color="0.3",
    )
    ax.set_title(
        f"State prediction on {sizes.env}: obs {sizes.obs_dim}, action {sizes.act_dim}, "
        f"width {sizes.width}, depth {sizes.depth}",
        fontsize=11,
    )
    return fig


def figure2(sizes: NetSizes) -> Figure:
    """Figure 2: actor and critic with their representations, and the aux losses reading z_a and z_c."""
    actor, critic = sizes.actor(), sizes.critic()
    biggest = max(layer.units for layer in [*actor, *critic])
    dx = 1.6
    za_x = dx * sizes.depth
    box_x, bw, bh = za_x + 0.7, 3.7, 1.5
    right = max(dx * (len(critic) - 1), box_x + bw) + 0.7
    fig, ax = _canvas((right + 1.6, 8.4), (-1.1, right), (-4.6, 4.6))
    pa = draw_layers(ax, actor, x0=0.0, y=2.6, dx=dx, biggest=biggest, full=2.6)
    pc = draw_layers(ax, critic, x0=0.0, y=-2.6, dx=dx, biggest=biggest, full=2.6)
    ax.text(-0.95, 2.6, "actor", rotation=90, ha="center", va="center", fontsize=12, weight="bold")
    ax.text(-0.95, -2.6, "critic", rotation=90, ha="center", va="center", fontsize=12, weight="bold")
    ax.add_patch(
        FancyBboxPatch(
            (box_x, -bh / 2),
            bw,
            bh,
            boxstyle="round,pad=0.05,rounding_size=0.15",
            fc=AUX_COLOUR,
            ec=FIXED["all"],
            lw=1.3,
            zorder=3,
        )
    )
    cx = box_x + bw / 2
    ax.text(cx, 0.38, "auxiliary losses", ha="center", va="center", fontsize=10.5, weight="bold", zorder=4)
    ax.text(cx, -0.05, "tc · prop · caus · repeat", ha="center", va="center", fontsize=9.5, zorder=4)
    ax.text(
        cx,
        -0.45,
        f"predict head: [z, a] → {sizes.width} → {sizes.obs_dim}",
        ha="center",
        va="center",
        fontsize=8,
        color="0.3",
        zorder=4,
    )
    za, zc = pa[sizes.depth], pc[sizes.depth]
    _arrow(
        ax,
        (za[0] + 0.1, za[1] - za[2] / 2 - 0.45),
        (box_x + 0.5, bh / 2 + 0.08),
        colour=FIXED["all"],
        connectionstyle="arc3,rad=0.2",
    )
    _arrow(
        ax,
        (zc[0] + 0.1, zc[1] + zc[2] / 2 + 0.5),
        (box_x + 0.5, -bh / 2 - 0.08),
        colour=FIXED["all"],
        connectionstyle="arc3,rad=-0.2",
    )
    ax.set_title(
        f"DDPG with robotic auxiliary losses on {sizes.env}: obs {sizes.obs_dim}, "
        f"action {sizes.act_dim}, width {sizes.width}, representation depth {sizes.depth}",
        fontsize=11,
    )
    return fig
