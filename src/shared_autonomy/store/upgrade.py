"""Databases written by earlier versions, brought to today's tables before anything is written.

``create_all`` neither renames nor adds a column of an existing table: what later versions
renamed is renamed here in place (``ALTER TABLE … RENAME COLUMN``, SQLite ≥ 3.25 and
PostgreSQL), then what they added is added, with the values it holds computed from what the
database already stores. A database opened only to be read is never changed: its columns are
read under today's names (:func:`readable_columns`).

>>> RENAMED_COLUMNS["step"]
{'satisfaction': 'rating'}
>>> RENAMED_COLUMNS["episode"]["overrides"], RENAMED_COLUMNS["episode"]["overrides_count"]
('override_rate', 'n_overrides')
"""

from __future__ import annotations

from collections.abc import Collection, Iterator
from contextlib import contextmanager
from typing import Any

from sqlalchemy import (
    ColumnElement,
    Connection,
    Engine,
    Float,
    case,
    cast,
    func,
    inspect,
    literal_column,
    select,
    text,
    update,
)

from shared_autonomy.store import schema
from shared_autonomy.transitions import Source
from shared_autonomy.vocabulary import EPISODE_RENAMES, STEP_RENAMES

RENAMED_COLUMNS: dict[str, dict[str, str]] = {
    schema.Episode.__tablename__: EPISODE_RENAMES,
    schema.Step.__tablename__: STEP_RENAMES,
}
"""Per table, the columns earlier versions wrote under another name: old name → today's."""

ADDED_EPISODE_COLUMNS = ("n_shown", "satisfaction_per_length", "override_rate_per_length")
"""Columns of ``episode`` that databases written before them lack (``create_all`` adds no
column to an existing table), by today's names: they are added after the renames."""


ADDED_STEP_COLUMNS = ("shown_wall", "shown_s", "decision_s", "plan_decision_s")
"""Columns of ``step`` that databases written before them lack: the prompts' times (empty for
the steps recorded before)."""

ADDED_EPISODE_MARKS = ("ended_by",)
"""Nullable columns of ``episode`` that databases written before them lack, left empty (no
earlier episode was ended by an experimenter)."""


def upgrade(engine: Engine) -> None:
    """Bring the tables of an earlier version to today's: renamed columns first, then the
    added ones (whose values are computed under today's names)."""
    rename_columns(engine)
    add_rates_per_shown(engine)
    add_prompt_times(engine)
    add_empty_columns(engine, schema.Episode, ADDED_EPISODE_MARKS)
    allow_rejected_updates(engine)
    widen_study_columns(engine)


WIDENED_STUDY_COLUMNS = {"seed": "BIGINT", "name": "TEXT", "policy": "TEXT"}
"""Columns of ``study`` earlier versions declared narrower (INTEGER, VARCHAR(200), VARCHAR(500))
than the settings they hold allow: a seed up to 2**63 - 1, any name and policy path."""


def widen_study_columns(engine: Engine) -> None:
    """Widen an older ``study`` table's seed, name and policy columns in place (PostgreSQL;
    SQLite enforces neither an integer's width nor a VARCHAR's length, so it needs nothing)."""
    table = schema.Study.__tablename__
    if engine.dialect.name != "postgresql" or table not in inspect(engine).get_table_names():
        return
    declared = {c["name"]: str(c["type"]).upper() for c in inspect(engine).get_columns(table)}
    narrow = [
        (name, wide)
        for name, wide in WIDENED_STUDY_COLUMNS.items()
        if name in declared and declared[name] != wide
    ]
    if not narrow:
        return
    quote = engine.dialect.identifier_preparer.quote
    changes = ", ".join(f"ALTER COLUMN {quote(name)} TYPE {wide}" for name, wide in narrow)
    with atomic(engine) as connection:
        connection.execute(text(f"ALTER TABLE {quote(table)} {changes}"))


NULLABLE_UPDATE_COLUMNS = ("policy_loss", "value_loss", "approx_kl")
"""Columns of ``update`` that earlier versions declared NOT NULL: a rejected update's losses
are NaN, which SQLite stores as NULL, so its episode could never be stored."""


@contextmanager
def atomic(engine: Engine) -> Iterator[Connection]:
    """One transaction around the statements of an upgrade step, DDL included: Python's
    sqlite3 runs an ``ALTER TABLE`` outside any transaction unless one was begun explicitly,
    so a process killed mid-step left a table renamed aside, or columns added and never
    filled, for good. Rolled back on any error; committed at the end."""
    with engine.connect() as connection:
        if engine.dialect.name == "sqlite":
            connection.exec_driver_sql("BEGIN IMMEDIATE")
        try:
            yield connection
        except BaseException:
            connection.rollback()
            raise
        connection.commit()


def allow_rejected_updates(engine: Engine) -> None:
    """Let an older ``update`` table hold a rejected update's missing losses (NULL).

    PostgreSQL drops the columns' NOT NULL in place. SQLite cannot, so the table is rebuilt in
    one transaction: renamed aside, created as today's, every row copied (ids included), the
    old one dropped; nothing refers to an update row, and a failure leaves the table as it
    was."""
    table = schema.Update.__tablename__
    if table not in inspect(engine).get_table_names():
        return
    columns = inspect(engine).get_columns(table)
    nullable = NULLABLE_UPDATE_COLUMNS
    strict = [c["name"] for c in columns if c["name"] in nullable and not c["nullable"]]
    if not strict:
        return
    quote = engine.dialect.identifier_preparer.quote
    with atomic(engine) as connection:
        if engine.dialect.name != "sqlite":
            for name in strict:
                connection.execute(
                    text(f"ALTER TABLE {quote(table)} ALTER COLUMN {quote(name)} DROP NOT NULL")
                )
            return
        aside = quote(f"{table}_before_nullable_losses")
        connection.execute(text(f"ALTER TABLE {quote(table)} RENAME TO {aside}"))
        schema.Base.metadata.create_all(connection, tables=[schema.Base.metadata.tables[table]])
        today = schema.Update.__table__.columns
        names = ", ".join(quote(c["name"]) for c in columns if c["name"] in today)
        connection.execute(
            text(f"INSERT INTO {quote(table)} ({names}) SELECT {names} FROM {aside}")
        )
        connection.execute(text(f"DROP TABLE {aside}"))


def add_prompt_times(engine: Engine) -> None:
    """Add the prompt-time columns to an older ``step`` table (nullable, left empty: the times
    of steps recorded before were not measured)."""
    add_empty_columns(engine, schema.Step, ADDED_STEP_COLUMNS)


def add_empty_columns(engine: Engine, model: Any, names: Collection[str]) -> None:
    """Add those of ``names`` that ``model``'s stored table lacks, nullable and empty."""
    if model.__tablename__ not in inspect(engine).get_table_names():
        return
    missing = _missing(engine, model, names)
    if missing:
        with atomic(engine) as connection:
            _add_columns(connection, engine, model, missing)


def _missing(engine: Engine, model: Any, names: Collection[str]) -> list[str]:
    """Those of ``names`` that ``model``'s stored table lacks."""
    stored = {c["name"] for c in inspect(engine).get_columns(model.__tablename__)}
    return [name for name in names if name not in stored]


def _add_columns(connection: Connection, engine: Engine, model: Any, names: list[str]) -> None:
    """Add ``names`` (columns of ``model``, nullable) to its stored table."""
    table, columns = model.__tablename__, model.__table__.columns
    for name in names:
        kind = columns[name].type.compile(engine.dialect)
        connection.execute(text(f"ALTER TABLE {table} ADD COLUMN {name} {kind}"))


def stored_columns(engine: Engine, table: str) -> set[str]:
    """The columns ``table`` holds, each by today's name (an old name translated)."""
    renamed = RENAMED_COLUMNS.get(table, {})
    return {renamed.get(c["name"], c["name"]) for c in inspect(engine).get_columns(table)}


def readable_columns(
    engine: Engine | Connection,
    model: Any,
    skip: Collection[str] = (),
    only: Collection[str] | None = None,
) -> list[ColumnElement[Any]]:
    """The columns of ``model``'s table the database holds (``only`` those, none of
    ``skip``), each labelled with today's name: a column stored under an old name is read
    from it, one the database lacks is left out."""
    table = model.__tablename__
    stored = {c["name"] for c in inspect(engine).get_columns(table)}
    old_name = {new: old for old, new in RENAMED_COLUMNS.get(table, {}).items()}
    quote = engine.dialect.identifier_preparer.quote
    out: list[ColumnElement[Any]] = []
    for current in model.__table__.columns:
        if current.name in skip or (only is not None and current.name not in only):
            continue
        if current.name in stored:
            out.append(current)
        elif old_name.get(current.name) in stored:
            # Qualified by its table, so that it reads the same in a join.
            old = f"{quote(table)}.{quote(old_name[current.name])}"
            out.append(literal_column(old, current.type).label(current.name))
    return out


def rename_columns(engine: Engine) -> None:
    """Rename, in place, the columns an earlier version wrote under an old name."""
    quote = engine.dialect.identifier_preparer.quote
    tables = set(inspect(engine).get_table_names())
    with atomic(engine) as connection:
        for table, renamed in RENAMED_COLUMNS.items():
            if table not in tables:
                continue
            stored = {c["name"] for c in inspect(connection).get_columns(table)}
            for old, new in renamed.items():
                if old in stored and new not in stored:
                    rename = f"RENAME COLUMN {quote(old)} TO {quote(new)}"
                    connection.execute(text(f"ALTER TABLE {quote(table)} {rename}"))


def add_rates_per_shown(engine: Engine) -> None:
    """Bring an older ``episode`` table to today's metrics before anything is written to it.

    The missing columns are added (nullable), the stored per-length rates move to the
    ``*_per_length`` columns, and ``n_shown``, ``satisfaction`` and ``override_rate`` are
    recomputed from the episode's steps, so that a resumed study holds one definition throughout.
    """
    missing = _missing(engine, schema.Episode, ADDED_EPISODE_COLUMNS)
    if not missing:
        return
    episode, step = schema.Episode, schema.Step
    shown = (
        select(func.count())
        .where(step.episode_id == episode.id, step.source != Source.HUMAN.value)
        .scalar_subquery()
    )
    denominator = case((shown > 0, shown), else_=1)
    with atomic(engine) as connection:
        _add_columns(connection, engine, episode, missing)
        connection.execute(
            update(episode)
            .where(episode.status == "complete")
            .values(
                n_shown=shown,
                satisfaction_per_length=episode.satisfaction,
                override_rate_per_length=episode.override_rate,
                satisfaction=cast(episode.n_positive, Float) / denominator,
                override_rate=cast(episode.n_overrides, Float) / denominator,
            )
        )
