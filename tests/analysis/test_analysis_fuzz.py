"""Property test of the analysis's boundary: any episode and questionnaire table gives the
statistics or a :class:`ConfigError` naming the problem, never another exception (issue 15's
fuzz target, bounded to a few seconds)."""

from __future__ import annotations

import warnings

import pandas as pd
from hypothesis import given, settings
from hypothesis import strategies as st

from shared_autonomy.analysis import StudyData, compute_stats
from shared_autonomy.analysis.results import StudyStats
from shared_autonomy.errors import ConfigError

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.integers(min_value=-3, max_value=12),
    st.sampled_from(["", "x", "0.5", None]),
)
cells = {
    "participant": st.sampled_from(["P01", "P02", "P03", "P04", 7]),
    "experiment": st.sampled_from(["EXP-1", "EXP-5", "EXP-3", ""]),
    "lh_step": st.one_of(st.sampled_from([0, 1, 9, -1]), numbers),
    "satisfaction": numbers,
    "override_rate": numbers,
    "task_return": numbers,
    "episode_length": numbers,
}
answers = {
    "participant": st.sampled_from(["P01", "P02", "P03"]),
    "experiment": st.sampled_from(["EXP-1", "EXP-5"]),
    "item": st.sampled_from([1, 2, 3, "4", 9]),
    "score": numbers,
}


def _rows(columns: dict[str, st.SearchStrategy[object]], most: int) -> st.SearchStrategy[list]:
    return st.lists(st.fixed_dictionaries(columns), max_size=most)


@settings(max_examples=120, deadline=None)
@given(episodes=_rows(cells, 24), questionnaire=_rows(answers, 12))
def test_any_table_is_analysed_or_refused_with_a_message(
    episodes: list[dict[str, object]], questionnaire: list[dict[str, object]]
) -> None:
    frame = pd.DataFrame(episodes, columns=list(cells))
    answers_frame = pd.DataFrame(questionnaire, columns=list(answers))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            data = StudyData.from_frames(frame, answers_frame)
            stats = compute_stats(data)
        except ConfigError as error:
            assert str(error)
        else:
            assert isinstance(stats, StudyStats)
