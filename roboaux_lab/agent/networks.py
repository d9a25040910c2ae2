"""Actor and critic of the thesis (spec section 1), stacked over members.

Representation g: (Dense(width) -> LayerNorm -> ReLU) x depth; z is the last ReLU's output.
Actor:  mu(s) = tanh(Dense_A(g_a(s))).
Critic: Q(s, a) = Dense_1(ReLU(LN(Dense_width([g_c(s), a])))): the action enters after the
representation, so the critic has depth + 1 hidden layers.
Kernels Glorot-uniform, biases 0, output layers U(-3e-3, 3e-3). Nothing is shared.
"""

from __future__ import annotations

import torch
from torch import Tensor

from roboaux_lab.config import NetConfig
from roboaux_lab.stacked import Params, block, dense_block, linear, uniform

OUT_INIT = 3e-3


def _representation(p: Params, obs_dim: int, net: NetConfig, gens: list[torch.Generator]) -> None:
    fan_in = obs_dim
    for i in range(net.depth):
        dense_block(p, f"repr.{i}", fan_in, net.width, gens, net.layer_norm)
        fan_in = net.width


def init_actor(obs_dim: int, act_dim: int, net: NetConfig, gens: list[torch.Generator]) -> Params:
    p: Params = {}
    _representation(p, obs_dim, net, gens)
    p["pi.w"] = uniform(net.width, act_dim, OUT_INIT, gens)
    p["pi.b"] = torch.zeros(len(gens), 1, act_dim)
    return p


def init_critic(obs_dim: int, act_dim: int, net: NetConfig, gens: list[torch.Generator]) -> Params:
    p: Params = {}
    _representation(p, obs_dim, net, gens)
    dense_block(p, "q.h", net.width + act_dim, net.width, gens, net.layer_norm)
    p["q.out.w"] = uniform(net.width, 1, OUT_INIT, gens)
    p["q.out.b"] = torch.zeros(len(gens), 1, 1)
    return p


def representation(p: Params, x: Tensor) -> Tensor:
    i = 0
    while f"repr.{i}.w" in p:
        x = block(p, f"repr.{i}", x)
        i += 1
    return x


def actor_head(p: Params, z: Tensor) -> Tensor:
    return torch.tanh(linear(z, p["pi.w"], p["pi.b"]))


def actor(p: Params, x: Tensor) -> Tensor:
    """(S, B, obs) normalised observations -> (S, B, A) actions in [-1, 1]."""
    return actor_head(p, representation(p, x))


def critic_head(p: Params, z: Tensor, a: Tensor) -> Tensor:
    h = block(p, "q.h", torch.cat([z, a], -1))
    return linear(h, p["q.out.w"], p["q.out.b"]).squeeze(-1)


def critic(p: Params, x: Tensor, a: Tensor) -> Tensor:
    """(S, B, obs), (S, B, A) -> Q (S, B)."""
    return critic_head(p, representation(p, x), a)


def repr_keys(p: Params) -> list[str]:
    return [k for k in p if k.startswith("repr.")]


def kernel_keys(p: Params) -> list[str]:
    return [k for k in p if k.endswith(".w")]
