"""The inference's input checks: every refusal names the argument, the value and the fix."""

from __future__ import annotations

import pytest
from inference_kit import PAPER, PAPER_G, PAPER_PRIOR

from shared_autonomy.errors import ConfigError, InvalidActionError, LayoutError
from shared_autonomy.inference import (
    InferenceConfig,
    align,
    explain_step,
    goal_probabilities,
    likelihoods,
)


def test_errors_name_the_argument() -> None:
    with pytest.raises(LayoutError, match=r"cell = \[4, 0\] is outside the band"):
        explain_step(PAPER, (4, 0), "L", PAPER_G, PAPER_PRIOR)
    with pytest.raises(InvalidActionError, match="human action B is impermissible at cell"):
        explain_step(PAPER, (0, 0), "B", PAPER_G, PAPER_PRIOR)
    with pytest.raises(InvalidActionError, match="not one of L, R, F, B"):
        explain_step(PAPER, (0, 0), "X", PAPER_G, PAPER_PRIOR)
    with pytest.raises(ConfigError, match="prior has 3 entries"):
        explain_step(PAPER, (0, 0), "L", PAPER_G, [0.5, 0.25, 0.25])
    with pytest.raises(ConfigError, match="non-negative"):
        explain_step(PAPER, (0, 0), "L", PAPER_G, [1.5, -0.5, 0.0, 0.0])
    with pytest.raises(LayoutError, match=r"goals\[1\] = \[1, 9\]"):
        explain_step(PAPER, (0, 0), "L", [(1, 1), (1, 9)], PAPER_PRIOR)
    with pytest.raises(ConfigError, match="goals is empty"):
        explain_step(PAPER, (0, 0), "L", [], PAPER_PRIOR)
    with pytest.raises(ConfigError, match="twice"):
        explain_step(PAPER, (0, 0), "L", [(1, 1), (1, 1)], PAPER_PRIOR)
    with pytest.raises(InvalidActionError, match="impermissible at cell"):
        align(PAPER, [(0, 0), (0, 6)], [0, 0], PAPER_G, PAPER_PRIOR)
    with pytest.raises(LayoutError, match=r"cells\[1\]"):
        likelihoods(PAPER, [(0, 0), (0, 7)], (1, 1))
    with pytest.raises(ConfigError, match="goal space of state"):
        align(PAPER, [(0, 0)], [0], PAPER_G, PAPER_PRIOR, goal_mask=[[False, False, False]])
    # The batched path refuses the goals the one-state path refuses (it computed on them).
    with pytest.raises(LayoutError, match=r"goals\[1\] = \[9, 40\] is outside the band"):
        align(PAPER, (0, 0), 0, [(1, 1), (9, 40)], PAPER_PRIOR)
    with pytest.raises(ConfigError, match=r"goals = \[\[1, 1\], \[1, 1\]\] lists a cell twice"):
        align(PAPER, (0, 0), 0, [(1, 1), (1, 1)], PAPER_PRIOR)
    with pytest.raises(ConfigError, match=r"goals\[1\] = .* lists a cell twice"):
        goal_probabilities([(0, 1), (0, 1)], [[(1, 1), (1, 0)], [(1, 4), (1, 4)]])
    with pytest.raises(LayoutError, match=r"goal = \[9, 9\] is outside the band"):
        likelihoods(PAPER, (0, 0), (9, 9))
    # a repeated cell that the goal mask leaves out is no goal of that state
    probabilities = goal_probabilities([(0, 1)], [[(1, 1), (1, 1)]], goal_mask=[[True, False]])
    assert probabilities.tolist() == [[1.0, 0.0]]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"beta": 1.0}, "beta = 1.0 must be <= 0"),
        ({"beta": float("nan")}, "finite"),
        ({"mode": "mean"}, "mode = 'mean'"),
        ({"hazard": 1.5}, "hazard = 1.5"),
    ],
)
def test_config_validation(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        InferenceConfig(**kwargs)  # type: ignore[arg-type]
