"""One typed configuration tree for a training run, its profiles and budgets.

The flow is one direction: defaults -> fidelity profile -> budget -> overrides (study file, arm,
command line) -> a frozen :class:`RunConfig`. Every field is recorded in the run's canonical JSON;
its SHA-256 identifies the job. This module is stdlib-only.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, is_dataclass, replace
from typing import Any, Literal, get_args, get_type_hints

SCHEMA_VERSION = 1  # bump when a field's meaning changes: old hashes must not match new jobs

Owner = Literal["actor", "critic"]
ApplyTo = Literal["actor", "critic", "both"]


class ConfigError(ValueError):
    """A bad config key or value; the message names it and the valid choices."""


@dataclass(frozen=True, slots=True)
class EnvConfig:
    id: str = "HalfCheetah-v5"
    """Any gymnasium id with a Box action space."""
    kwargs: dict[str, Any] = field(default_factory=dict)
    """Passed to gymnasium.make (e.g. Ant-v5 use_contact_forces)."""


@dataclass(frozen=True, slots=True)
class NetConfig:
    width: int = 64
    """Units per hidden layer (the thesis suspects 64 is a bottleneck)."""
    depth: int = 2
    """Dense -> LayerNorm -> ReLU blocks in each representation g."""
    layer_norm: bool = True


@dataclass(frozen=True, slots=True)
class DDPGConfig:
    actor_lr: float = 1e-4
    critic_lr: float = 1e-3
    critic_l2: float = 1e-2
    """Coefficient c of c * 1/2 ||W||^2 over the critic's kernels (tf l2_regularizer)."""
    gamma: float = 0.99
    tau: float = 0.001
    """Target soft update; thesis Table 1 says 0.001, the released code ran 0.01."""
    batch_size: int = 64
    replay_size: int = 1_000_000
    obs_clip: float = 5.0
    obs_var_floor: float = 1e-2
    """std = sqrt(max(var, floor)): the baselines RunningMeanStd floor, std >= 0.1."""
    noise_initial_std: float = 0.2
    noise_desired_std: float = 0.2
    noise_coef: float = 1.01
    noise_adapt_interval: int = 50
    """Train steps between parameter-noise adaptations."""
    adam_eps: float = 1e-8
    backprop: Literal["manual", "autograd"] = "manual"
    """How gradients are computed: hand-written backward passes (fast; the aux step only where
    every loss has an analytic gradient, else autograd) or autograd throughout. Both give the same
    gradients to float rounding; joint updates and the per-epoch diagnostics use autograd."""


@dataclass(frozen=True, slots=True)
class AuxConfig:
    losses: tuple[str, ...] = ()
    """Registered aux losses (tc, prop, caus, repeat, predict); empty = no aux."""
    apply_to: ApplyTo = "both"
    lam: float = 10.0
    """Similarity rate: sim(x) = exp(-lam * magnitude(x))."""
    weights: dict[str, float] = field(default_factory=dict)
    """Per-loss weight (default 1); the released code parsed these and never used them."""
    update: Literal["separate", "joint"] = "separate"
    """separate: own Adam over the representations after the RL steps (as coded);
    joint: the aux terms are added to the actor / critic losses."""
    pair_min: int = 100
    pair_max: int = 200


@dataclass(frozen=True, slots=True)
class NormConfig:
    name: str = "continuous"
    """Registered normaliser: none, clip, initial, continuous."""
    eps: float = 1e-5
    """continuous: L / (|L| + eps) (1e-9 for the published runs, 1e-5 in the final code)."""
    main_losses: bool = True
    """continuous: also normalise the actor and critic losses (thesis 6.3, and the code)."""
    aux_ratio: float = 0.5
    """Eq. 15: per network the aux terms sum to aux_ratio x mean over tasks (the code's /(2 n))."""
    clip_value: float = 1.0
    """clip: the norm threshold C ("e.g. unit value")."""
    clip_mode: Literal["per_tensor", "global"] = "per_tensor"
    init_samples: int = 320
    """initial: batch size of the one measurement (batch_size * 5 in the code)."""


@dataclass(frozen=True, slots=True)
class LoopConfig:
    epochs: int = 500
    cycles: int = 20
    rollout_steps: int = 100
    train_steps: int = 50
    warmup_cycles: int = 5
    """Cycles of epoch 0 that only collect data (500 steps)."""
    eval_every: int = 10
    """Epochs between deterministic evaluations (0 = never); the last epoch always evaluates."""
    eval_episodes: int = 3
    diag_every_epoch: bool = True
    """Per-aux-loss gradient norms and cosines on the last train step of each epoch."""


@dataclass(frozen=True, slots=True)
class FidelityConfig:
    """Each divergence between the thesis text and the released code, as its own switch."""

    profile: str = "thesis"
    timeout_is_terminal: bool = False
    """Released code: a time-limit end is terminal (no bootstrap)."""
    legacy_actor_aux_bug: bool = False
    """Released code: actor-side aux losses train a discarded noise copy, never the actor."""
    legacy_ignore_apply_to: bool = False
    """Released code: --aux-apply is never wired, aux always goes to both owners."""
    legacy_predict_head_only: bool = False
    """Released code: predict trains only its head, never the representation."""
    legacy_dup_l2: bool = False
    """Released code: the critic representation's kernels get L2 twice."""
    legacy_pair_range: bool = False
    """Released code: every batch (aux or not) draws j from [1, N-202] (sampletwice)."""
    pairs_same_episode: bool = False
    """Forbid pairs (j, k) across an episode boundary (mask them out of the pair losses). The text
    is silent and the code allowed them; on Humanoid, whose early episodes last 20-30 steps, a
    pair 100-200 steps apart is then never valid and prop, caus and repeat do nothing."""
    legacy_aux_lr_actor: bool = False
    """Released code: the aux step uses the actor's lr for both representations."""
    legacy_initial_norm_shared: bool = False
    """Released code: initial-loss constants are measured on the critic and divide both owners."""
    adam_tf_epsilon: bool = False
    """TF/MpiAdam epsilon (added to sqrt(v), not sqrt(v_hat))."""


@dataclass(frozen=True, slots=True)
class RunConfig:
    env: EnvConfig = field(default_factory=EnvConfig)
    net: NetConfig = field(default_factory=NetConfig)
    ddpg: DDPGConfig = field(default_factory=DDPGConfig)
    aux: AuxConfig = field(default_factory=AuxConfig)
    norm: NormConfig = field(default_factory=NormConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    fidelity: FidelityConfig = field(default_factory=FidelityConfig)
    seed: int = 0
    budget: str = "full"

    def to_dict(self) -> dict[str, Any]:
        return _to_plain(self)

    def canonical_json(self) -> str:
        payload = {"schema_version": SCHEMA_VERSION, **self.to_dict()}
        return json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)

    def config_hash(self) -> str:
        return hashlib.sha256(self.canonical_json().encode()).hexdigest()

    def without_seed(self) -> RunConfig:
        """The config a pack shares: equal for jobs that differ only in seed."""
        return replace(self, seed=0)


# --- profiles and budgets -------------------------------------------------------------------

PROFILES: dict[str, dict[str, Any]] = {
    # What the text describes, with the released code's bugs fixed. Where the text is silent
    # (loss norms, normalising the main losses), the code's choice is already the default.
    "thesis": {"fidelity.profile": "thesis"},
    # Bug-compatible with github.com/TCherici/RoboticAuxiliaryLosses (spec section 7).
    "code": {
        "fidelity.profile": "code",
        "fidelity.timeout_is_terminal": True,
        "fidelity.legacy_actor_aux_bug": True,
        "fidelity.legacy_ignore_apply_to": True,
        "fidelity.legacy_predict_head_only": True,
        "fidelity.legacy_dup_l2": True,
        "fidelity.legacy_pair_range": True,
        "fidelity.legacy_aux_lr_actor": True,
        "fidelity.legacy_initial_norm_shared": True,
        "fidelity.adam_tf_epsilon": True,
        "ddpg.tau": 0.01,
        "ddpg.noise_adapt_interval": 1,
    },
}

BUDGETS: dict[str, dict[str, Any]] = {
    "full": {"loop.epochs": 500},
    "quick": {"loop.epochs": 50},
    # Seconds per MuJoCo env: for tests and the demo. 300 warm-up steps keep pairs (k <= j+200)
    # and the code profile's j <= N-202 range valid from the first train step.
    "smoke": {
        "loop.epochs": 3,
        "loop.cycles": 5,
        "loop.rollout_steps": 100,
        "loop.train_steps": 20,
        "loop.warmup_cycles": 3,
        "loop.eval_every": 3,
        "loop.eval_episodes": 1,
    },
}


def make_config(
    *,
    profile: str = "thesis",
    budget: str = "full",
    overrides: Mapping[str, Any] | None = None,
    epochs: int | None = None,
) -> RunConfig:
    """Resolve a run config: defaults -> profile -> budget -> overrides -> epochs."""
    if profile not in PROFILES:
        raise ConfigError(f"unknown profile {profile!r}; valid: {', '.join(PROFILES)}")
    if budget not in BUDGETS:
        raise ConfigError(f"unknown budget {budget!r}; valid: {', '.join(BUDGETS)}")
    cfg = apply_overrides(RunConfig(budget=budget), PROFILES[profile])
    cfg = apply_overrides(cfg, BUDGETS[budget])
    cfg = apply_overrides(cfg, dict(overrides or {}))
    if epochs is not None:
        cfg = apply_overrides(cfg, {"loop.epochs": epochs})
    cfg = canonical_names(cfg)
    check_values(cfg)
    return cfg


def canonical_names(cfg: RunConfig) -> RunConfig:
    """Aliases to canonical registry names, losses in registry order: one job, one hash."""
    from roboaux_lab.losses import AUX_LOSSES, NORMALISERS  # lazy: keeps this module stdlib-only
    from roboaux_lab.registry import UnknownNameError

    try:
        names = {AUX_LOSSES.canonical(n) for n in cfg.aux.losses}
        weights = {AUX_LOSSES.canonical(k): v for k, v in cfg.aux.weights.items()}
        norm = NORMALISERS.canonical(cfg.norm.name)
    except UnknownNameError as e:
        raise ConfigError(str(e)) from None
    if len(names) != len(cfg.aux.losses):
        raise ConfigError(f"config key 'aux.losses' names a loss twice: {list(cfg.aux.losses)}")
    ordered = tuple(sorted(names))
    return replace(
        cfg, aux=replace(cfg.aux, losses=ordered, weights=weights), norm=replace(cfg.norm, name=norm)
    )


def config_keys() -> list[str]:
    """Every dotted key an override may name."""
    return _keys(RunConfig)


def apply_overrides(cfg: RunConfig, overrides: Mapping[str, Any]) -> RunConfig:
    """Return cfg with dotted keys ("aux.losses", "seed") replaced; unknown keys raise."""
    for key, value in overrides.items():
        cfg = _set(cfg, key.split("."), value, key)
    return cfg


def _set(obj: Any, path: list[str], value: Any, full_key: str) -> Any:
    names = {f.name: f for f in fields(obj)}
    head = path[0]
    if head not in names:
        valid = [k for k in config_keys() if k.startswith(full_key.rsplit(".", 1)[0])] or config_keys()
        raise ConfigError(f"unknown config key {full_key!r}; valid: {', '.join(valid)}")
    hints = get_type_hints(type(obj))
    current = getattr(obj, head)
    if len(path) > 1:
        if not is_dataclass(current):
            raise ConfigError(f"config key {full_key!r}: {head!r} has no sub-keys")
        return replace(obj, **{head: _set(current, path[1:], value, full_key)})
    if is_dataclass(current):
        if not isinstance(value, Mapping):
            raise ConfigError(f"config key {full_key!r} is a section; give a table of its keys")
        prefix = full_key + "."
        return replace(obj, **{head: apply_overrides_section(current, value, prefix)})
    return replace(obj, **{head: _coerce(value, hints[head], full_key)})


def apply_overrides_section(section: Any, values: Mapping[str, Any], prefix: str) -> Any:
    for key, value in values.items():
        section = _set(section, key.split("."), value, prefix + key)
    return section


def _is_number(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v)


# plain field types: (accepts, what it must be, canonical form)
_SCALARS: dict[Any, tuple[Any, str, Any]] = {
    bool: (lambda v: isinstance(v, bool), "true or false", bool),
    int: (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer", int),
    float: (_is_number, "a finite number", float),
    str: (lambda v: isinstance(v, str), "a string", str),
}


def _coerce(value: Any, tp: Any, key: str) -> Any:
    """Check a plain-data value against a field's type; return it in canonical form."""
    origin = getattr(tp, "__origin__", None)
    if origin is Literal:
        choices = get_args(tp)
        if value not in choices:
            raise ConfigError(f"config key {key!r}: {value!r} is not one of {', '.join(map(str, choices))}")
        return value
    if tp in _SCALARS:
        accepts, what, canonical = _SCALARS[tp]
        if not accepts(value):
            raise ConfigError(f"config key {key!r} must be {what}, got {value!r}")
        return canonical(value)
    if origin is tuple:
        if isinstance(value, str):
            value = [value] if value else []
        if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"config key {key!r} must be a list of names, got {value!r}")
        return tuple(value)
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"config key {key!r} must be a table, got {value!r}")
        return dict(value)
    raise ConfigError(f"config key {key!r}: unsupported type {tp}")  # pragma: no cover


def check_values(cfg: RunConfig) -> None:
    """Range checks that no type can express."""
    lp, d, a = cfg.loop, cfg.ddpg, cfg.aux
    positive = {
        "loop.epochs": lp.epochs,
        "loop.cycles": lp.cycles,
        "loop.rollout_steps": lp.rollout_steps,
        "ddpg.batch_size": d.batch_size,
        "ddpg.replay_size": d.replay_size,
        "net.width": cfg.net.width,
        "net.depth": cfg.net.depth,
        "ddpg.noise_adapt_interval": d.noise_adapt_interval,
    }
    for key, v in positive.items():
        if v <= 0:
            raise ConfigError(f"config key {key!r} must be positive, got {v}")
    if lp.train_steps < 0 or lp.eval_every < 0 or (lp.eval_every and lp.eval_episodes < 1):
        raise ConfigError(
            "config keys 'loop.train_steps', 'loop.eval_every' must be >= 0 and "
            "'loop.eval_episodes' >= 1 when evaluating"
        )
    if not 0 <= lp.warmup_cycles < lp.cycles * lp.epochs:
        raise ConfigError("config key 'loop.warmup_cycles' must leave at least one training cycle")
    if not 1 <= a.pair_min <= a.pair_max:
        raise ConfigError("config keys 'aux.pair_min' <= 'aux.pair_max' must hold, both >= 1")
    if len(set(a.losses)) != len(a.losses):
        raise ConfigError(f"config key 'aux.losses' names a loss twice: {list(a.losses)}")
    unknown = set(a.weights) - set(a.losses)
    if unknown:
        raise ConfigError(f"config key 'aux.weights' names losses not in aux.losses: {sorted(unknown)}")


def _to_plain(obj: Any) -> Any:
    if is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _to_plain(getattr(obj, f.name)) for f in fields(obj)}
    if isinstance(obj, tuple | list):
        return [_to_plain(v) for v in obj]
    if isinstance(obj, dict):
        return {str(k): _to_plain(v) for k, v in obj.items()}
    return obj


def from_dict(data: Mapping[str, Any]) -> RunConfig:
    """Rebuild a RunConfig from :meth:`RunConfig.to_dict` output (e.g. a stored config)."""
    plain = {k: v for k, v in data.items() if k != "schema_version"}
    return apply_overrides(RunConfig(), _flatten(plain))


def _flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    sections = {f.name for f in fields(RunConfig) if is_dataclass(f.default_factory)}  # type: ignore[arg-type]
    for k, v in d.items():
        if not prefix and k in sections and isinstance(v, Mapping):
            out.update({f"{k}.{kk}": vv for kk, vv in v.items()})
        else:
            out[prefix + k] = v
    return out


def _keys(tp: type) -> list[str]:
    out: list[str] = []
    hints = get_type_hints(tp)
    for f in fields(tp):
        sub = hints[f.name]
        if isinstance(sub, type) and dataclasses.is_dataclass(sub):
            out += [f"{f.name}.{k}" for k in _keys(sub)]
        else:
            out.append(f.name)
    return out
