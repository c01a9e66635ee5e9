"""The shared PPO's settings, the record of one update, and the warning of a rejected one."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from shared_autonomy.errors import ConfigError
from shared_autonomy.ppo import PPOConfig


class UpdateRejectedWarning(RuntimeWarning):
    """A long-horizon update met a non-finite value and was rejected."""


def _whole(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


@dataclass(frozen=True)
class SPPOConfig(PPOConfig):
    """Settings of the shared PPO: PPO's hyper-parameters (:class:`~shared_autonomy.ppo.PPOConfig`:
    paper §3.2, else SB3/cleanrl PPO's; the entropy bonus also keeps π0 from collapsing on a
    few human samples) and the long-horizon update's own."""

    minibatch_size: int = 5
    """Samples per gradient step (paper: batch size 5)."""
    human_credit: str = "immediate"
    """How the human's reward terms (``c2 R2 + c3 R3 + c4 R4``) are credited: ``immediate``
    adds them to the advantage of the action they judged, and GAE with ``V_φ`` runs over the
    task term ``c1 R1`` alone (the critic learns the task's value); ``gae`` runs GAE over the
    whole reward ``R`` (the critic learns its value). Why ``immediate``: a rating or an
    override is a judgement of the action just shown, not a reward the world pays later;
    people's evaluative feedback is best taken as myopic credit (TAMER: Knox & Stone, K-CAP
    2009; COACH, which reads feedback as the advantage: MacGlashan et al., ICML 2017), and
    under GAE each ±8 rating would be smeared over the steps before it, a noise far larger than
    the one signal per step it is."""
    max_epochs: int = 10
    """Cap on passes over the samples per update (SB3's ``n_epochs``)."""
    target_kl: float = math.inf
    """Stop after the pass whose KL(π_old ‖ π_θ), averaged over the samples, exceeds this;
    ``math.inf`` (the default) never stops on it. Why no bound by default: paper §3.2 takes
    the "commonly used settings" of Stable-Baselines3 (Raffin et al. 2021), whose PPO has no KL
    stop (``target_kl=None``), so its update is bounded by the clip range and the epochs
    alone. A bound of 0.02 (this setting's default until issue 13 part 6) held each update to a
    fraction of what one episode's feedback asks: the policy left π0's habits slowly, and
    EXP-2..4 spent the whole study half-way, in loops the person overrode (measured in the
    README, "The long-horizon update")."""
    human_choice_anchor: str = "policy"
    """The ratio's denominator for an action the person chose (their direct action, or the
    next best they left after overriding): ``policy`` takes π_old(a|s) with weight 1, as for
    an on-policy sample, so that the update raises it by up to the clip range whatever π0
    thought of it; ``behaviour`` takes its stored behaviour probability (1 for a direct
    action, the renormalised probability for a next best), which makes the ratio π_θ(a|s)
    itself: an action π0 found unlikely then moves in proportion to that small probability,
    and ten episodes of corrections barely move it."""
    kl_backtrack: bool = True
    """With a finite ``target_kl``: after the pass that overshoots it, scale that pass's step
    back by halves until the KL is within it (TRPO's backtracking line search; Schulman et
    al., ICML 2015). One pass is N/5 Adam steps, and on the ~40 samples of one episode the
    first pass alone overshoots 0.02 two- to four-fold, so without it a ``target_kl`` would
    bound nothing."""
    plateau_tol: float = 0.001
    """Stop when a pass lowers the full-batch loss by less than this fraction of it
    (0 disables)."""
    normalize_advantage: bool = True
    """Divide advantages by their root mean square (not centred: the sign the human's
    feedback gave a sample is never flipped)."""
    reuse_weight_cap: float = 1.0
    """Truncation c̄ of the importance weight of re-used samples."""
    seed: int = 0
    """Seed of the minibatch shuffling (combined with the update count). A study derives each
    run's from its own seed (a study refuses another: ``[sppo] seed`` in a study file, or
    ``StudyConfig(sppo=SPPOConfig(seed=...))`` in code)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        checks: list[tuple[str, bool, str]] = [
            (
                "minibatch_size",
                _whole(self.minibatch_size) and self.minibatch_size >= 1,
                "an integer >= 1",
            ),
            ("human_credit", self.human_credit in ("immediate", "gae"), "'immediate' or 'gae'"),
            (
                "human_choice_anchor",
                self.human_choice_anchor in ("policy", "behaviour"),
                "'policy' or 'behaviour'",
            ),
            ("max_epochs", _whole(self.max_epochs) and self.max_epochs >= 1, "an integer >= 1"),
            ("target_kl", self.target_kl > 0, "positive (use math.inf to disable)"),
            ("plateau_tol", 0 <= self.plateau_tol < math.inf, "finite and >= 0 (0 disables)"),
            ("reuse_weight_cap", self.reuse_weight_cap > 0, "positive"),
            # Checked here, not at the first update (after the episode had been played).
            ("seed", _whole(self.seed) and 0 <= self.seed < 2**63, "an integer in 0..2**63 - 1"),
        ]
        for name, ok, rule in checks:
            value = getattr(self, name)
            if not ok or (isinstance(value, float) and math.isnan(value)):
                raise ConfigError(f"SPPOConfig.{name} = {value} must be {rule}")


@dataclass(frozen=True)
class UpdateStats:
    """What one long-horizon update did (stored by the study with the episode)."""

    accepted: bool
    """False when a non-finite value rejected the update (the policy is unchanged)."""
    epochs: int
    gradient_steps: int
    n_samples: int
    n_fresh: int
    n_reused: int
    policy_loss: float
    """Clipped-surrogate loss (negated objective) over all samples after the update."""
    value_loss: float
    entropy: float
    approx_kl: float
    """KL(π_old ‖ π_θ) averaged over the samples (exact, over the 4 actions)."""
    clip_fraction: float
    """Share of sample-gradients cut off by the clip, over all minibatch steps."""
    duration_s: float
    stop_reason: str
    """``target_kl``, ``plateau``, ``max_epochs``, ``no_samples`` or why it was rejected."""

    def as_dict(self) -> dict[str, object]:
        return asdict(self)
