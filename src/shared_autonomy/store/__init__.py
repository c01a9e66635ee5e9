"""The study database (§6 storage): SQLite by default, PostgreSQL by URL.

- :class:`StudyStore` writes studies, participants, runs, episodes, steps, updates,
  checkpoints and questionnaires (a person's steps committed one by one, a simulated
  participant's episode in one transaction);
- :func:`read_study_frames` reads a database back as data frames (the analysis input);
- :func:`export_study` writes one CSV per table (and Parquet where pyarrow is installed).
"""

from typing import TYPE_CHECKING, Any

from shared_autonomy.store.database import (
    EpisodeMetrics,
    FinishedEpisode,
    StudyRecord,
    StudyStore,
    database_url,
)

if TYPE_CHECKING:
    from shared_autonomy.store.export import export_study, read_study_frames, study_frames

_EXPORT = ("export_study", "read_study_frames", "study_frames")


def __getattr__(name: str) -> Any:
    # The export's names load pandas (half a second) only when asked for: a study's runs,
    # and a worker process that runs them, write without it.
    if name in _EXPORT:
        from shared_autonomy.store import export

        return getattr(export, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "EpisodeMetrics",
    "FinishedEpisode",
    "StudyRecord",
    "StudyStore",
    "database_url",
    "export_study",
    "read_study_frames",
    "study_frames",
]
