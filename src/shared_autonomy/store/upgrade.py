"""Databases written by earlier versions, brought to today's tables before anything is written.

``create_all`` adds no column to an existing table: what later versions added is added here,
and the values it holds are computed from what the database already stores.
"""

from __future__ import annotations

from sqlalchemy import Engine, Float, case, cast, func, inspect, select, text, update

from shared_autonomy.store import schema
from shared_autonomy.transitions import Source

ADDED_EPISODE_COLUMNS = ("shown", "satisfaction_per_length", "overrides_per_length")
"""Columns of ``episode`` that databases written before them lack (``create_all`` adds no
column to an existing table)."""


def add_rates_per_shown(engine: Engine) -> None:
    """Bring an older ``episode`` table to today's metrics before anything is written to it.

    The missing columns are added (nullable), the stored per-length rates move to the
    ``*_per_length`` columns, and ``shown``, ``satisfaction`` and ``overrides`` are recomputed
    from the episode's steps, so that a resumed study holds one definition throughout.
    """
    name = schema.Episode.__tablename__
    columns = schema.Episode.__table__.columns
    stored = {c["name"] for c in inspect(engine).get_columns(name)}
    missing = [name for name in ADDED_EPISODE_COLUMNS if name not in stored]
    if not missing:
        return
    episode, step = schema.Episode, schema.Step
    shown = (
        select(func.count())
        .where(step.episode_id == episode.id, step.source != Source.HUMAN.value)
        .scalar_subquery()
    )
    denominator = case((shown > 0, shown), else_=1)
    with engine.begin() as connection:
        for column in missing:
            kind = columns[column].type.compile(engine.dialect)
            connection.execute(text(f"ALTER TABLE {name} ADD COLUMN {column} {kind}"))
        connection.execute(
            update(episode)
            .where(episode.status == "complete")
            .values(
                shown=shown,
                satisfaction_per_length=episode.satisfaction,
                overrides_per_length=episode.overrides,
                satisfaction=cast(episode.positives, Float) / denominator,
                overrides=cast(episode.overrides_count, Float) / denominator,
            )
        )
