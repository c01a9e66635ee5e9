"""Tables of the study database (SQLAlchemy 2, SQLite or PostgreSQL).

``study`` 1—n ``participant``; a ``run`` is one participant in one experiment; a run has
``episode`` rows (one per LH step), each with its ``step`` rows (every field the protocol
returns), its ``update`` (the shared-PPO statistics) and its ``checkpoint`` (the policy after
that LH step, with hash, and the state needed to resume); a run ends with its
``questionnaire`` answers.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Integer,
    LargeBinary,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

SCHEMA_VERSION = 1


def now() -> datetime:
    return datetime.now(UTC)


class Base(DeclarativeBase):
    type_annotation_map = {dict[str, Any]: JSON, list[Any]: JSON}  # noqa: RUF012 (SQLAlchemy's hook)


class Study(Base):
    __tablename__ = "study"

    id: Mapped[int] = mapped_column(primary_key=True)
    # The study's own name, seed and policy path are as long as its settings allow: a seed
    # up to 2**63 - 1 (PostgreSQL's INTEGER held 2**31 - 1), any name and path.
    name: Mapped[str] = mapped_column(Text)
    seed: Mapped[int] = mapped_column(BigInteger)
    layout: Mapped[str] = mapped_column(String(200))
    policy: Mapped[str] = mapped_column(Text)
    policy_sha256: Mapped[str] = mapped_column(String(64))
    experiments: Mapped[list[Any]] = mapped_column(JSON)
    participants: Mapped[int] = mapped_column(Integer)
    episodes: Mapped[int] = mapped_column(Integer)
    settings: Mapped[dict[str, Any]] = mapped_column(JSON)
    schema_version: Mapped[int] = mapped_column(Integer, default=SCHEMA_VERSION)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=now)


class Participant(Base):
    __tablename__ = "participant"
    __table_args__ = (UniqueConstraint("study_id", "name"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("study.id", ondelete="CASCADE"))
    name: Mapped[str] = mapped_column(String(100))
    kind: Mapped[str] = mapped_column(String(20))
    """``simulated`` or ``human``."""
    seed: Mapped[int] = mapped_column(Integer)
    params: Mapped[dict[str, Any]] = mapped_column(JSON)


class Run(Base):
    __tablename__ = "run"
    __table_args__ = (UniqueConstraint("participant_id", "experiment"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("study.id", ondelete="CASCADE"))
    participant_id: Mapped[int] = mapped_column(ForeignKey("participant.id", ondelete="CASCADE"))
    experiment: Mapped[str] = mapped_column(String(50))
    position: Mapped[int] = mapped_column(Integer)
    """The experiment's place in the study's order."""
    status: Mapped[str] = mapped_column(String(20), default="pending")
    """``pending``, ``running`` or ``done``."""
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)


class Episode(Base):
    __tablename__ = "episode"
    __table_args__ = (UniqueConstraint("run_id", "lh_step"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("run.id", ondelete="CASCADE"))
    lh_step: Mapped[int] = mapped_column(Integer)
    seed: Mapped[int] = mapped_column(Integer)
    status: Mapped[str] = mapped_column(String(20), default="running")
    """``running`` while its steps are written, ``complete`` once its metrics are."""
    success: Mapped[bool | None] = mapped_column(Boolean, nullable=True)
    truncated: Mapped[bool | None] = mapped_column(Boolean, nullable=True)
    episode_length: Mapped[int | None] = mapped_column(Integer, nullable=True)
    n_executed: Mapped[int | None] = mapped_column(Integer, nullable=True)
    """Actions that moved the world (the length without the overridden ones)."""
    n_positive: Mapped[int | None] = mapped_column(Integer, nullable=True)
    n_negative: Mapped[int | None] = mapped_column(Integer, nullable=True)
    n_overrides: Mapped[int | None] = mapped_column(Integer, nullable=True)
    n_direct: Mapped[int | None] = mapped_column(Integer, nullable=True)
    n_shown: Mapped[int | None] = mapped_column(Integer, nullable=True)
    """Autonomous actions shown to the person (steps whose source is not ``human``); NULL in a
    database written before this column existed."""
    satisfaction: Mapped[float | None] = mapped_column(Float, nullable=True)
    """Positive evaluations per autonomous action shown (§6.3)."""
    override_rate: Mapped[float | None] = mapped_column(Float, nullable=True)
    """Overrides per autonomous action shown (§6.3)."""
    satisfaction_per_length: Mapped[float | None] = mapped_column(Float, nullable=True)
    """The paper's literal satisfaction: positive evaluations per episode length."""
    override_rate_per_length: Mapped[float | None] = mapped_column(Float, nullable=True)
    """The paper's literal override rate: overrides per episode length."""
    task_return: Mapped[float | None] = mapped_column(Float, nullable=True)
    elapsed_s: Mapped[float | None] = mapped_column(Float, nullable=True)
    ended_by: Mapped[str | None] = mapped_column(String(20), nullable=True)
    """``experimenter`` when the experimenter's dashboard ended the episode early (it then
    counts as truncated); NULL when it ended on success or at the step limit."""
    started_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=now)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)


class Step(Base):
    __tablename__ = "step"
    __table_args__ = (UniqueConstraint("episode_id", "step"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    episode_id: Mapped[int] = mapped_column(ForeignKey("episode.id", ondelete="CASCADE"))
    step: Mapped[int] = mapped_column(Integer)
    source: Mapped[str] = mapped_column(String(20))
    proposed_by: Mapped[str | None] = mapped_column(String(20), nullable=True)
    cell_r: Mapped[int] = mapped_column(Integer)
    cell_theta: Mapped[int] = mapped_column(Integer)
    action: Mapped[int] = mapped_column(Integer)
    behaviour_prob: Mapped[float] = mapped_column(Float)
    r1: Mapped[float] = mapped_column(Float)
    r2: Mapped[float] = mapped_column(Float)
    r3: Mapped[float] = mapped_column(Float)
    r4: Mapped[float] = mapped_column(Float)
    reward: Mapped[float] = mapped_column(Float)
    override: Mapped[bool] = mapped_column(Boolean)
    rating: Mapped[int] = mapped_column(Integer)
    """The operator's rating of the action: −1, 0 or +1."""
    direct_action: Mapped[int | None] = mapped_column(Integer, nullable=True)
    goal_r: Mapped[int | None] = mapped_column(Integer, nullable=True)
    goal_theta: Mapped[int | None] = mapped_column(Integer, nullable=True)
    terminated: Mapped[bool] = mapped_column(Boolean)
    truncated: Mapped[bool] = mapped_column(Boolean)
    mask: Mapped[int] = mapped_column(Integer)
    """Permissible actions as bits: bit ``a`` set when action ``a`` is permissible."""
    probs: Mapped[list[Any]] = mapped_column(JSON)
    """Probabilities shown (π_sh when the source is ``shft``)."""
    prior: Mapped[list[Any]] = mapped_column(JSON)
    likelihood: Mapped[list[Any] | None] = mapped_column(JSON, nullable=True)
    obs: Mapped[bytes] = mapped_column(LargeBinary)
    """The encoded state, float32 little-endian."""
    next_obs: Mapped[bytes] = mapped_column(LargeBinary)
    shown_wall: Mapped[float | None] = mapped_column(Float, nullable=True)
    """When this record's prompt was shown, s since the Unix epoch (real participants only;
    :mod:`shared_autonomy.session.timing`)."""
    shown_s: Mapped[float | None] = mapped_column(Float, nullable=True)
    """When it was shown, monotonic s since the episode began."""
    decision_s: Mapped[float | None] = mapped_column(Float, nullable=True)
    """How long the person took to answer it, s."""
    plan_decision_s: Mapped[float | None] = mapped_column(Float, nullable=True)
    """The decision time of the plan-start prompt that opened this record's step, if any."""


class Update(Base):
    __tablename__ = "update"
    __table_args__ = (UniqueConstraint("episode_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    episode_id: Mapped[int] = mapped_column(ForeignKey("episode.id", ondelete="CASCADE"))
    accepted: Mapped[bool] = mapped_column(Boolean)
    epochs: Mapped[int] = mapped_column(Integer)
    n_samples: Mapped[int] = mapped_column(Integer)
    # A rejected update (a non-finite loss or gradient) has no losses: NULL.
    policy_loss: Mapped[float | None] = mapped_column(Float, nullable=True)
    value_loss: Mapped[float | None] = mapped_column(Float, nullable=True)
    approx_kl: Mapped[float | None] = mapped_column(Float, nullable=True)
    clip_fraction: Mapped[float] = mapped_column(Float)
    duration_s: Mapped[float] = mapped_column(Float)
    stats: Mapped[dict[str, Any]] = mapped_column(JSON)


class Checkpoint(Base):
    __tablename__ = "checkpoint"
    __table_args__ = (UniqueConstraint("episode_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    episode_id: Mapped[int] = mapped_column(ForeignKey("episode.id", ondelete="CASCADE"))
    sha256: Mapped[str] = mapped_column(String(64))
    """Hash of the policy's weights after this LH step."""
    policy: Mapped[bytes] = mapped_column(LargeBinary)
    """The policy checkpoint file's bytes (``Policy.from_bytes``; what ``Policy.save``
    writes)."""
    state: Mapped[bytes] = mapped_column(LargeBinary)
    """Everything a resumed run continues from (policy, shared PPO, buffer): an archive of
    arrays and a versioned JSON header (:class:`shared_autonomy.store.checkpoint.RunState`).
    Databases of earlier versions hold a pickle here, which is refused, never loaded."""


class Questionnaire(Base):
    __tablename__ = "questionnaire"
    __table_args__ = (UniqueConstraint("run_id", "item"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("run.id", ondelete="CASCADE"))
    item: Mapped[int] = mapped_column(Integer)
    score: Mapped[int] = mapped_column(Integer)
    synthetic: Mapped[bool] = mapped_column(Boolean)


class Workload(Base):
    """A real participant's raw NASA-TLX after one run (``[procedure] tlx``)."""

    __tablename__ = "workload"
    __table_args__ = (UniqueConstraint("run_id", "scale"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("run.id", ondelete="CASCADE"))
    scale: Mapped[str] = mapped_column(String(20))
    """One of ``mental, physical, temporal, performance, effort, frustration``."""
    score: Mapped[int] = mapped_column(Integer)
    """0..100 in steps of 5 (performance: 0 perfect, 100 failure)."""


class Comment(Base):
    """A real participant's free-text comment after one run (``[procedure] comment``)."""

    __tablename__ = "comment"

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("run.id", ondelete="CASCADE"), unique=True)
    text: Mapped[str] = mapped_column(Text)
