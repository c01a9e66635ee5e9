"""The robot backend protocol (Block VIII) and the bookkeeping every backend shares.

A backend executes the task-level decisions on a robot: the per-step session calls
:meth:`~RobotBackend.move` after each executed action, :meth:`~RobotBackend.grab` and
:meth:`~RobotBackend.release` on the world's grab and unload events, and
:meth:`~RobotBackend.undo` when the human overrides (Algorithm 2's "return to s"). Each call
returns when the motion is done, with its :class:`MoveOutcome`. The protocol, rewards and
learning never depend on which backend runs.

:class:`CellBackend` keeps the books once for every implementation — where the end-effector
is, what it carries, where each object lies, the history that :meth:`~CellBackend.undo`
reverses — and checks every call against them; a concrete backend fills in the physical
hooks (``_home``, ``_move``, ``_undo``, ``_grab``, ``_release``).
"""

from __future__ import annotations

import numbers
from abc import ABC, abstractmethod
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.env.layout import Cell, Layout, load_layout
from shared_autonomy.errors import InvalidActionError


class Motion(StrEnum):
    """What a backend call did."""

    HOME = "home"
    """Start of an episode: objects on their cells, hand empty, arm at the start cell."""
    MOVE = "move"
    """Option O1: one cell to a neighbour, along the envelope arc or straight along a radius."""
    GRAB = "grab"
    """Option O2 grab: lower, close the fingers, lift."""
    RELEASE = "release"
    """Option O2 release: lower, open the fingers, lift."""
    UNDO = "undo"
    """Return to the pose, load and object placement before the last move."""


@dataclass(frozen=True)
class MoveOutcome:
    """How one backend call went, reported when its motion is done."""

    motion: Motion
    """Which call this is."""
    target: Cell
    """The cell the call was to end at."""
    cell: Cell
    """The cell the end-effector is in at the end (measured on a physical backend)."""
    reached: bool
    """The end-effector ended within the backend's tolerance of the target pose."""
    error_mm: float
    """Distance of the end-effector from the target pose at the end, mm."""
    duration_s: float
    """Time the motion took, s (simulated or real; 0 on an instant backend)."""
    objects: tuple[int, ...] = ()
    """Object slots grabbed or released by this call (``layout.objects`` indices)."""


@runtime_checkable
class RobotBackend(Protocol):
    """What the per-step session needs from a robot.

    Cells are ``(r, θ)`` of the layout the backend was built for; the example in
    :mod:`shared_autonomy.robot` drives a :class:`~shared_autonomy.robot.grid.GridBackend`.
    """

    @property
    def layout(self) -> Layout:
        """The layout the backend executes."""
        ...

    @property
    def cell(self) -> Cell:
        """The cell the end-effector was last sent to."""
        ...

    def home(self) -> MoveOutcome:
        """Start an episode: every object back on its cell, hand empty, at the start cell."""
        ...

    def move(self, from_cell: Cell, to_cell: Cell) -> MoveOutcome:
        """Move between neighbouring cells (O1); ``from_cell`` must be the current cell."""
        ...

    def grab(self, cell: Cell) -> MoveOutcome:
        """Grab the object standing at ``cell``, the current cell (O2)."""
        ...

    def release(self, cell: Cell) -> MoveOutcome:
        """Release everything carried at ``cell``, the current cell (O2)."""
        ...

    def undo(self) -> MoveOutcome:
        """Return to the state before the last move, undoing its grabs and releases too."""
        ...


@runtime_checkable
class FrameSource(Protocol):
    """A backend that can draw its scene (the console shows it beside the cell view)."""

    def render(self, width: int | None = None, height: int | None = None) -> NDArray[np.uint8]:
        """An RGB image ``(height, width, 3)`` of the scene now."""
        ...


@dataclass(frozen=True)
class Spot:
    """Where an object lies: a cell and the index of its spot inside the cell.

    Spot 0 is the cell's key point, where the layout puts objects; objects released into a
    cell take its spots in order (see :meth:`~shared_autonomy.robot.poses.CellPoses.slot`).
    """

    cell: Cell
    index: int = 0


@dataclass
class _Step:
    """One move and the grabs and releases done at its arrival cell, for :meth:`undo`."""

    start: Cell
    end: Cell
    events: list[tuple[Motion, dict[int, Spot]]] = field(default_factory=list)


class CellBackend(ABC):
    """Shared bookkeeping and argument checks; subclasses implement the motion hooks.

    Args:
        layout: a :class:`~shared_autonomy.env.Layout` or the name or path of one.
    """

    def __init__(self, layout: Layout | str) -> None:
        self._layout = load_layout(layout)
        self._cell: Cell = self._layout.start
        self._carried: list[int] = []
        self._spots: dict[int, Spot] = {}
        self._history: list[_Step] = []
        self._reset_books()

    # ------------------------------------------------------------------ state

    @property
    def layout(self) -> Layout:
        return self._layout

    @property
    def cell(self) -> Cell:
        return self._cell

    @property
    def carried(self) -> tuple[int, ...]:
        """Object slots in the hand, in the order they were grabbed."""
        return tuple(self._carried)

    def object_cells(self) -> dict[int, Cell | None]:
        """Where each object lies according to the books (``None`` while carried)."""
        return {
            k: (None if k in self._carried else self._spots[k].cell)
            for k in range(len(self._layout.objects))
        }

    def object_spots(self) -> dict[int, Spot | None]:
        """The spot each object lies at according to the books (``None`` while carried)."""
        return {
            k: (None if k in self._carried else self._spots[k])
            for k in range(len(self._layout.objects))
        }

    def _reset_books(self) -> None:
        self._cell = self._layout.start
        self._carried = []
        self._spots = {k: Spot(cell) for k, cell in enumerate(self._layout.objects)}
        self._history = []

    # ------------------------------------------------------------------ protocol

    def home(self) -> MoveOutcome:
        self._reset_books()
        return _as(self._home(), Motion.HOME, self._layout.start)

    def move(self, from_cell: Cell, to_cell: Cell) -> MoveOutcome:
        from_cell, to_cell = _as_cell(from_cell), _as_cell(to_cell)
        if from_cell != self._cell:
            raise InvalidActionError(
                f"move from {list(from_cell)}: the end-effector is at {list(self._cell)}; "
                "pass the current cell as from_cell (call undo() or home() to go elsewhere)"
            )
        if not self._layout.contains(to_cell):
            raise InvalidActionError(
                f"move to {list(to_cell)}: outside layout {self._layout.name!r} "
                f"(r in 0..{self._layout.rings - 1}, θ in {self._layout.sectors[0]}.."
                f"{self._layout.sectors[1]})"
            )
        if abs(from_cell[0] - to_cell[0]) + abs(from_cell[1] - to_cell[1]) != 1:
            raise InvalidActionError(
                f"move from {list(from_cell)} to {list(to_cell)}: a move goes to a neighbouring "
                "cell, one ring (r ± 1) or one sector (θ ± 1) away; split it into such moves"
            )
        outcome = self._move(from_cell, to_cell, bool(self._carried))
        self._cell = to_cell
        self._history.append(_Step(start=from_cell, end=to_cell))
        return _as(outcome, Motion.MOVE, to_cell)

    def grab(self, cell: Cell) -> MoveOutcome:
        cell = self._here(cell, "grab")
        standing = [
            k
            for k, spot in self._spots.items()
            if k not in self._carried
            and spot == Spot(self._layout.objects[k])
            and spot.cell == cell
        ]
        if not standing:
            raise InvalidActionError(
                f"grab at {list(cell)}: no object stands there; objects still standing: "
                + str([list(self._spots[k].cell) for k in self._standing()])
            )
        room = self._layout.capacity - len(self._carried)
        if room <= 0:
            raise InvalidActionError(
                f"grab at {list(cell)}: the hand already carries {len(self._carried)} objects, "
                f"the layout's capacity; release them first"
            )
        grabbed = {k: self._spots[k] for k in standing[:room]}
        outcome = self._grab(cell, grabbed)
        self._carried.extend(grabbed)
        self._record(Motion.GRAB, grabbed)
        return replace(outcome, motion=Motion.GRAB, target=cell, objects=tuple(grabbed))

    def release(self, cell: Cell) -> MoveOutcome:
        cell = self._here(cell, "release")
        if not self._carried:
            raise InvalidActionError(
                f"release at {list(cell)}: the hand is empty; grab an object first"
            )
        taken = {
            spot.index
            for k, spot in self._spots.items()
            if spot.cell == cell and k not in self._carried
        }
        taken |= {0} if cell in self._layout.objects else set()
        released: dict[int, Spot] = {}
        index = 0
        for k in self._carried:
            while index in taken:
                index += 1
            released[k] = Spot(cell, index)
            taken.add(index)
        outcome = self._release(cell, released)
        self._carried = []
        self._spots.update(released)
        self._record(Motion.RELEASE, released)
        return replace(outcome, motion=Motion.RELEASE, target=cell, objects=tuple(released))

    def undo(self) -> MoveOutcome:
        if not self._history:
            raise InvalidActionError("undo(): no move to undo since home(); undo follows a move")
        step = self._history.pop()
        duration = 0.0
        for motion, spots in reversed(step.events):
            if motion is Motion.GRAB:
                duration += self._release(step.end, spots).duration_s
                self._carried = [k for k in self._carried if k not in spots]
                self._spots.update(spots)
            else:
                duration += self._grab(step.end, spots).duration_s
                self._carried.extend(spots)
        outcome = self._undo(step.start, step.end, bool(self._carried))
        self._cell = step.start
        return replace(
            outcome,
            motion=Motion.UNDO,
            target=step.start,
            duration_s=outcome.duration_s + duration,
        )

    # ------------------------------------------------------------------ helpers

    def _standing(self) -> list[int]:
        return [
            k
            for k, spot in self._spots.items()
            if k not in self._carried and spot == Spot(self._layout.objects[k])
        ]

    def _here(self, cell: Cell, what: str) -> Cell:
        cell = _as_cell(cell)
        if cell != self._cell:
            raise InvalidActionError(
                f"{what} at {list(cell)}: the end-effector is at {list(self._cell)}; "
                f"{what} acts at the current cell"
            )
        return cell

    def _record(self, motion: Motion, spots: dict[int, Spot]) -> None:
        if self._history and self._history[-1].end == self._cell:
            self._history[-1].events.append((motion, dict(spots)))

    # ------------------------------------------------------------------ hooks

    @abstractmethod
    def _home(self) -> MoveOutcome:
        """Put every object on its cell, open the hand, bring the arm to the start cell."""

    @abstractmethod
    def _move(self, start: Cell, end: Cell, carrying: bool) -> MoveOutcome:
        """Move the end-effector between the cells (O1)."""

    @abstractmethod
    def _undo(self, start: Cell, end: Cell, carrying: bool) -> MoveOutcome:
        """Reverse the last move, from ``end`` back to ``start``, along the same path."""

    @abstractmethod
    def _grab(self, cell: Cell, objects: dict[int, Spot]) -> MoveOutcome:
        """Grab ``objects`` from their spots in ``cell``, ending above its key point (O2)."""

    @abstractmethod
    def _release(self, cell: Cell, objects: dict[int, Spot]) -> MoveOutcome:
        """Release the carried ``objects`` at the given spots of ``cell`` (O2)."""


def arrived(motion: Motion, target: Cell, duration_s: float = 0.0) -> MoveOutcome:
    """The outcome of a call that ended exactly on ``target`` (an instant backend's, or one
    whose arm reported arrival)."""
    return MoveOutcome(
        motion=motion, target=target, cell=target, reached=True, error_mm=0.0,
        duration_s=duration_s,
    )  # fmt: skip


def _as(outcome: MoveOutcome, motion: Motion, target: Cell) -> MoveOutcome:
    """``outcome`` reported as the call ``motion`` to ``target`` (a copy only where a hook
    reported otherwise: the instant backend's outcomes already say so)."""
    if outcome.motion is motion and outcome.target == target:
        return outcome
    return replace(outcome, motion=motion, target=target)


def _as_cell(cell: Cell) -> Cell:
    """``cell`` as a pair of Python ints; refused unless both are integers (0.7 was cut to 0,
    and True read as 1)."""
    try:
        r, theta = cell
    except (TypeError, ValueError):
        raise InvalidActionError(f"cell {cell!r} must be a pair (r, θ) of integers") from None
    if not all(isinstance(v, numbers.Integral) and not isinstance(v, bool) for v in (r, theta)):
        raise InvalidActionError(f"cell {cell!r} must be a pair (r, θ) of integers")
    return (int(r), int(theta))
