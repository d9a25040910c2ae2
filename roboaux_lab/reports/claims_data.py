"""The thesis' qualitative results (figures 4-8) as data: what each claims, in its own words.

The thesis gives no numbers, only directions read off its figures (1M steps, continuous
normalisation, aux on both networks, ``return_history``). Each :class:`Claim` names the study that
reproduces its figure, the env, the arm and the arm it is compared with, by the labels of the study
files (``studies/*.toml``), and a direction (:data:`DIRECTIONS`). :mod:`roboaux_lab.reports.claims`
measures each one in the store. Section numbers are the thesis' ("§5.2 Individual losses").

"Not effective" in §5.2 is read as *no gain* (it says the loss does not help, not that it leaves
the return unchanged); the prediction task's "not able to significantly impact" as *no effect*.
"""

from __future__ import annotations

from dataclasses import dataclass

DIRECTIONS = {
    "helps": "the arm's final return is higher than the baseline's",
    "hurts": "the arm's final return is lower than the baseline's",
    "no effect": "the arm's final return is the baseline's, within the margin",
    "no gain": "the arm's final return is not higher than the baseline's by more than the margin",
    "changes": "the arm's final return differs from the baseline's by more than the margin",
    "better-than": "the arm's final return is higher than the named comparator arm's",
    "descriptive": "read off the figure (gradients, loss curves, single runs); not scored",
}
"""Each direction a claim may take, and what it says about the final-return difference."""

NO_AUX = "no aux"
S51 = "§5.1 Actor, critic, or joint application"
S52 = "§5.2 Individual losses"
S53 = "§5.3 Joint auxiliary losses implementation"
S7 = "§7 Results of loss normalization"
S8 = "§8 Discussion"
S9 = "§9 Conclusion"


@dataclass(frozen=True, slots=True)
class Claim:
    """One qualitative result of the thesis, and the comparison that checks it."""

    id: str
    figure: str
    study: str
    env: str | None
    """The env id of the study file (v5; the thesis ran v2); None for a claim over several envs."""
    arm: str | None
    """The arm's label in the study file; None for a descriptive claim over several arms."""
    baseline: str | None
    """The arm it is compared with: no aux, the normaliser's own no-aux arm, or a comparator."""
    direction: str
    quote: str
    where: str
    note: str = ""
    """Why a descriptive claim is not scored, or how the quote is read."""

    @property
    def scored(self) -> bool:
        return self.direction != "descriptive"


def _seen(
    id: str, figure: str, study: str, env: str | None, arm: str | None, quote: str, where: str, note: str
) -> Claim:
    """A descriptive claim: kept beside the others, but not scored (``note`` says why)."""
    return Claim(id, figure, study, env, arm, None, "descriptive", quote, where, note)


def _fig4() -> list[Claim]:
    either = (
        "the application of the auxiliary loss to either actor or critic improves performance over the "
        "base model"
    )
    most = "the performance improves most when the auxiliary losses are applied to actor and critic jointly"
    env, study = "Humanoid-v5", "actor-critic"
    return [
        Claim("fig4/actor", "figure4", study, env, "actor", NO_AUX, "helps", either, S51),
        Claim("fig4/critic", "figure4", study, env, "critic", NO_AUX, "helps", either, S51),
        Claim("fig4/both", "figure4", study, env, "both", NO_AUX, "helps", most, S51),
        Claim("fig4/both>actor", "figure4", study, env, "both", "actor", "better-than", most, S51),
        Claim("fig4/both>critic", "figure4", study, env, "both", "critic", "better-than", most, S51),
    ]


# Figure 5, per loss: the thesis' sentence and its direction in each env.
_FIG5: dict[str, tuple[str, dict[str, str]]] = {
    "tc": (
        "The temporal coherence task, while not effective for Ant and Humanoid, improve performance in "
        "HalfCheetah and HumanoidStandUp",
        {"Ant": "no gain", "HalfCheetah": "helps", "Humanoid": "no gain", "HumanoidStandup": "helps"},
    ),
    "prop": (
        "proportionality task addition is significantly improving the performance of the model in Ant, "
        "while not being effective in HumanoidStandUp and hurting performance in HalfCheetah and Humanoid",
        {"Ant": "helps", "HalfCheetah": "hurts", "Humanoid": "hurts", "HumanoidStandup": "no gain"},
    ),
    "caus": (
        "The causality task addition hurts performance in the Ant environment, but is very effective in "
        "HalfCheetah, Humanoid and HumanoidStandUp",
        {"Ant": "hurts", "HalfCheetah": "helps", "Humanoid": "helps", "HumanoidStandup": "helps"},
    ),
    "repeat": (
        "repeatability is not very effective in Ant and HumanoidStandUp, significantly hurts performance "
        "in HalfCheetah, but improves performance in Humanoid",
        {"Ant": "no gain", "HalfCheetah": "hurts", "Humanoid": "helps", "HumanoidStandup": "no gain"},
    ),
}
PREDICT = "it is clear that the prediction task is not able to significantly impact the training performance"
FIG5_ENVS = ("Ant", "HalfCheetah", "Humanoid", "HumanoidStandup")


def _fig5() -> list[Claim]:
    study, fig = "individual-losses", "figure5"
    out = [
        Claim(f"fig5/{env}/{loss}", fig, study, f"{env}-v5", loss, NO_AUX, by_env[env], quote, S52)
        for loss, (quote, by_env) in _FIG5.items()
        for env in FIG5_ENVS
    ]
    out += [
        Claim(f"fig5/{env}/predict", fig, study, f"{env}-v5", "predict", NO_AUX, "no effect", PREDICT, S8)
        for env in FIG5_ENVS
    ]
    summary = "follows from the per-env claims above; read them together"
    nowhere = "there is no auxiliary loss which guarantees an improvement across all environments"
    each = "in each environment evaluated specific individual losses improved performance"
    late = "The application of individual auxiliary losses [...] affect performance mostly further in the run"
    shape = "about the curves' shape, not the final return: read figure 5"
    return [
        *out,
        _seen("fig5/no-loss-everywhere", fig, study, None, None, nowhere, S52, summary),
        _seen("fig5/every-env-has-one", fig, study, None, None, each, S9, summary),
        _seen("fig5/gains-late", fig, study, None, None, late, S8, shape),
    ]


def _fig6_7() -> list[Claim]:
    quote = "Concurrent application of all robotic auxiliary losses proved however to be less successful"
    seeds = (
        "in the training with seed 1 the causality loss is being optimized and proportionality loss is "
        "ignored, and the opposite happens in seed 2. Because of this, there is a significant difference "
        "in model performance"
    )
    study = "joint-losses"
    out = [
        Claim(f"fig6/{env}", "figure6", study, f"{env}-v5", "all", NO_AUX, "no gain", quote, S9)
        for env in FIG5_ENVS
    ]
    note = "about two single runs' aux loss curves: read figure 7"
    return [*out, _seen("fig7/seed-decides", "figure7", study, "Humanoid-v5", "all", seeds, S53, note)]


def _fig8() -> list[Claim]:
    only = (
        "only the continuous loss normalization technique application results in a change of performance "
        "when applying auxiliary losses to the model"
    )
    words = {
        "none": only,
        "clip": "the final performance of the model remains unaffected by auxiliary losses",
        "initial": "Nonetheless, the performance of the model is unaffected by the addition of whichever "
        "auxiliary loss.",
        "continuous": only,
    }
    study, fig, env = "normalisers", "figure8", "Humanoid-v5"
    out = [
        Claim(
            f"fig8/{norm}",
            fig,
            study,
            env,
            f"{norm}, caus",
            f"{norm}, no aux",
            "changes" if norm == "continuous" else "no effect",
            quote,
            S7,
        )
        for norm, quote in words.items()
    ]
    clip = (
        "the re-scaling of the critic gradient to be in the same range as that of the actor and "
        "auxiliary losses. However, the total auxiliary loss' gradient quickly descends"
    )
    initial = (
        "results in the auxiliary loss' gradients to be significantly higher at the start, in a range "
        "similar to that of the critic network"
    )
    grads = "about the gradient norms, not the return: read figure 8"
    return [
        *out,
        _seen("fig8/clip-gradients", fig, study, env, "clip, caus", clip, S7, grads),
        _seen("fig8/initial-gradients", fig, study, env, "initial, caus", initial, S7, grads),
    ]


CLAIMS: tuple[Claim, ...] = (*_fig4(), *_fig5(), *_fig6_7(), *_fig8())
"""Every claim of figures 4-8, in figure order."""
