"""Maximum likelihood of a person's answers: hand values, and recovery from a simulated person."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from shared_autonomy.calibration import episode_answers, fit_person, records_of
from shared_autonomy.calibration.likelihood import LAPSE, _answer_probabilities
from shared_autonomy.channels import EXPERIMENTS
from shared_autonomy.env import FellerBuncherEnv, load_layout
from shared_autonomy.errors import ConfigError
from shared_autonomy.operators import OperatorParams, SimulatedOperator
from shared_autonomy.policy import load_base_policy
from shared_autonomy.session import EpisodeResult, Session

TRUE = OperatorParams(
    leniency=0.3,
    override_propensity=0.4,
    arc_first=False,
    order=(2, 0, 1),
    feedback_noise=0.03,
    mistake_rate=0.02,
    goal_change_rate=0.0,  # the likelihood does not model goal changes
)


def _episodes(params: OperatorParams, experiment: str, n: int) -> list[EpisodeResult]:
    policy = load_base_policy("paper")
    session = Session(
        FellerBuncherEnv(encoder=policy.encoder_name),
        policy,
        SimulatedOperator(params, name="P", seed=5),
        EXPERIMENTS[experiment],
    )
    return [session.run_episode(seed=100 + k, lh_step=k) for k in range(n)]


def test_answer_probabilities_match_hand_values() -> None:
    lam, rho, nu = 0.3, 0.4, 0.1
    p, _ = _answer_probabilities(lam, rho, nu)
    cells = p.reshape(3, 3, 2, 3)  # class (own, lenient, away) × rating × overridden × state
    free, repeated, forbidden = 1, 2, 0
    # A lenient proposal rated +1 and let run: a true +1 kept, or a −1 flipped and not overridden.
    hand = lam * (1 - nu) + (1 - lam) * nu * (1 - rho)
    assert cells[1, 2, 0, free] == pytest.approx((1 - LAPSE) * hand + LAPSE / 4)
    # An away proposal rated −1 and overridden; when repeated it is overridden for sure.
    assert cells[2, 0, 1, free] == pytest.approx((1 - LAPSE) * (1 - nu) * rho + LAPSE / 4)
    assert cells[2, 0, 1, repeated] == pytest.approx((1 - LAPSE) * (1 - nu) + LAPSE / 4)
    # One's own action is never overridden: only the lapse explains it.
    assert cells[0, 2, 1, free] == pytest.approx(LAPSE / 4)
    # A skipped rating is missing data: over overridden-or-not the answers sum to 1.
    assert cells[:, 1, :, free].sum(axis=1) == pytest.approx(np.ones(3))
    assert cells[:, [0, 2]][..., forbidden].sum(axis=(1, 2)) == pytest.approx(np.ones(3))


def test_the_fit_recovers_a_simulated_persons_parameters_order_and_route() -> None:
    layout = load_layout("paper")
    results = _episodes(TRUE, "EXP-3", 12)
    answers = [
        episode_answers(layout, EXPERIMENTS["EXP-3"], records_of(r.transitions), r.n_direct)
        for r in results
    ]
    assert sum(len(a.windows) for a in answers) == sum(r.n_direct for r in results) > 20
    fit = fit_person("P", answers, layout.objects)
    assert fit.order == TRUE.order and fit.arc_first is TRUE.arc_first
    assert fit.hypotheses == 12 and fit.tied == 1
    assert fit.leniency == pytest.approx(TRUE.leniency, abs=0.15)
    assert fit.override_propensity == pytest.approx(TRUE.override_propensity, abs=0.15)
    assert fit.feedback_noise is not None and fit.feedback_noise < 0.1
    assert fit.rationality is not None and fit.rationality > 1.5
    assert fit.direct_rate == 1.0  # this person uses every window
    assert fit.proposals == sum(r.n_shown for r in results)


def test_without_direct_actions_their_parameters_have_no_evidence() -> None:
    layout = load_layout("paper")
    results = _episodes(replace(TRUE, arc_first=True), "EXP-1", 3)
    answers = [
        episode_answers(layout, EXPERIMENTS["EXP-1"], records_of(r.transitions)) for r in results
    ]
    fit = fit_person("P", answers, layout.objects)
    assert fit.windows == 0
    assert fit.rationality is None and fit.mistake_rate is None and fit.direct_rate is None
    assert set(fit.values()) == {"leniency", "override_propensity", "feedback_noise", "skip_rate"}
    assert fit.skip_rate == 0.0  # this person rated every action


def test_the_share_of_unrated_proposals_is_the_skip_rate() -> None:
    """A person who leaves ratings out: their rate was not fitted (every calibrated population
    rated every action), and the unrated answers only counted as missing."""
    layout = load_layout("paper")
    results = _episodes(replace(TRUE, skip_rate=0.3), "EXP-1", 4)
    answers = [
        episode_answers(layout, EXPERIMENTS["EXP-1"], records_of(r.transitions)) for r in results
    ]
    fit = fit_person("P", answers, layout.objects)
    shown = [p for a in answers for p in a.proposals]
    assert fit.skip_rate == sum(p.rating == 0 for p in shown) / len(shown)
    assert fit.skip_rate == pytest.approx(0.3, abs=0.1)


def test_replays_refuse_records_that_do_not_fit() -> None:
    result = _episodes(TRUE, "EXP-3", 1)[0]
    records = records_of(result.transitions)
    paper, lab = load_layout("paper"), load_layout("lab")
    with pytest.raises(ConfigError, match="direct actions in the records, 99 in the episode"):
        episode_answers(paper, EXPERIMENTS["EXP-3"], records, n_direct=99)
    with pytest.raises(ConfigError, match="pass the study's layout with --layout"):
        episode_answers(lab, EXPERIMENTS["EXP-3"], records)
    with pytest.raises(ConfigError, match="the episode was not written to its end"):
        overridden = next(i for i, r in enumerate(records) if r.source == "overridden")
        episode_answers(paper, EXPERIMENTS["EXP-3"], records[: overridden + 1])


def test_more_than_six_objects_are_refused() -> None:
    objects = tuple((1, t) for t in range(7))
    with pytest.raises(ConfigError, match=r"the layout has 7 objects: .* limited to 6 objects"):
        fit_person("P", [], objects)
