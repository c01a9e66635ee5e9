"""The study database (§6 storage): SQLite by default, PostgreSQL by URL.

- :class:`StudyStore` writes studies, participants, runs, episodes, steps, updates,
  checkpoints and questionnaires (a person's steps committed one by one, a simulated
  participant's episode in one transaction);
- :func:`read_study_frames` reads a database back as data frames (the analysis input);
- :func:`export_study` writes one CSV per table (and Parquet where pyarrow is installed).
"""

from shared_autonomy.store.database import (
    EpisodeMetrics,
    FinishedEpisode,
    StudyRecord,
    StudyStore,
    database_url,
)
from shared_autonomy.store.export import export_study, read_study_frames, study_frames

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
