"""Actor and critic of the thesis (spec section 1), stacked over members.

Representation g: (Dense(width) -> LayerNorm -> ReLU) x depth; z is the last ReLU's output.
Actor:  mu(s) = tanh(Dense_A(g_a(s))).
Critic (``net.critic_action``):
  after_repr (the thesis): Q(s, a) = Dense_1(ReLU(LN(Dense_width([g_c(s), a])))): the action
    enters after the representation, so the critic has depth + 1 hidden layers;
  input (SB3's MlpPolicy): Q(s, a) = Dense_1(g_c([s, a])): depth hidden layers, and the
    critic's representation z_c is a function of (s, a).
Init (``net.init``): glorot: kernels Glorot-uniform, biases 0, output layers U(-3e-3, 3e-3) (TF);
torch: every layer as torch.nn.Linear (kaiming_uniform(a=sqrt(5)) kernels, which is
U(+-1/sqrt(fan_in)), and biases U(+-1/sqrt(fan_in))). Nothing is shared. Which layout a set of
parameters has is read from its keys (``q.h`` exists only after_repr), as the layers are.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from roboaux_lab.config import NetConfig
from roboaux_lab.stacked import Params, block, dense_block, linear, uniform

OUT_INIT = 3e-3


def _dense(
    p: Params, name: str, fan_in: int, width: int, net: NetConfig, gens: list[torch.Generator]
) -> None:
    """A Dense -> [LayerNorm] -> ReLU block's parameters under ``name``, initialised per ``net.init``."""
    if net.init == "glorot":
        dense_block(p, name, fan_in, width, gens, net.layer_norm)
        return
    _torch_linear(p, name, fan_in, width, gens)
    if net.layer_norm:
        p[f"{name}.ln_g"] = torch.ones(len(gens), 1, width)
        p[f"{name}.ln_b"] = torch.zeros(len(gens), 1, width)


def _torch_linear(p: Params, name: str, fan_in: int, fan_out: int, gens: list[torch.Generator]) -> None:
    """torch.nn.Linear's init: kernel and bias U(+-1/sqrt(fan_in)), each member from its generator."""
    bound = 1.0 / math.sqrt(fan_in)
    p[f"{name}.w"] = uniform(fan_in, fan_out, bound, gens)
    p[f"{name}.b"] = uniform(1, fan_out, bound, gens)


def _output(
    p: Params, name: str, fan_in: int, fan_out: int, net: NetConfig, gens: list[torch.Generator]
) -> None:
    if net.init == "torch":
        _torch_linear(p, name, fan_in, fan_out, gens)
        return
    p[f"{name}.w"] = uniform(fan_in, fan_out, OUT_INIT, gens)
    p[f"{name}.b"] = torch.zeros(len(gens), 1, fan_out)


def _representation(p: Params, in_dim: int, net: NetConfig, gens: list[torch.Generator]) -> None:
    fan_in = in_dim
    for i in range(net.depth):
        _dense(p, f"repr.{i}", fan_in, net.width, net, gens)
        fan_in = net.width


def init_actor(obs_dim: int, act_dim: int, net: NetConfig, gens: list[torch.Generator]) -> Params:
    p: Params = {}
    _representation(p, obs_dim, net, gens)
    _output(p, "pi", net.width, act_dim, net, gens)
    return p


def init_critic(obs_dim: int, act_dim: int, net: NetConfig, gens: list[torch.Generator]) -> Params:
    p: Params = {}
    if net.critic_action == "input":
        _representation(p, obs_dim + act_dim, net, gens)
    else:
        _representation(p, obs_dim, net, gens)
        _dense(p, "q.h", net.width + act_dim, net.width, net, gens)
    _output(p, "q.out", net.width, 1, net, gens)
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


def action_at_input(p: Params) -> bool:
    """Whether these critic parameters take the action at the representation's input."""
    return "q.h.w" not in p


def critic_input(p: Params, x: Tensor, a: Tensor) -> Tensor:
    """What the critic's representation reads: s, or [s, a] when the action enters at the input."""
    return torch.cat([x, a], -1) if action_at_input(p) else x


def critic_head(p: Params, z: Tensor, a: Tensor) -> Tensor:
    """Q from the representation's output z; ``a`` enters here only after_repr (at the input, z
    holds it already)."""
    if action_at_input(p):
        return linear(z, p["q.out.w"], p["q.out.b"]).squeeze(-1)
    h = block(p, "q.h", torch.cat([z, a], -1))
    return linear(h, p["q.out.w"], p["q.out.b"]).squeeze(-1)


def critic(p: Params, x: Tensor, a: Tensor) -> Tensor:
    """(S, B, obs), (S, B, A) -> Q (S, B)."""
    return critic_head(p, representation(p, critic_input(p, x, a)), a)


def repr_keys(p: Params) -> list[str]:
    return [k for k in p if k.startswith("repr.")]


def kernel_keys(p: Params) -> list[str]:
    return [k for k in p if k.endswith(".w")]
