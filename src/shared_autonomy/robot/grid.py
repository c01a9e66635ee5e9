"""The instant grid backend: the default for simulated studies.

Every call completes at once, exactly on target: the end-effector is wherever the cell world
says it is. It keeps the same books as a physical backend (what is carried, where each
object lies, what :meth:`~GridBackend.undo` reverses), so a session written against it runs
unchanged on the arm.

>>> from shared_autonomy.robot import GridBackend
>>> robot = GridBackend("paper")
>>> robot.home().cell
(0, 0)
>>> robot.move((0, 0), (1, 0)).cell            # F: onto the tree at [1, 0]
(1, 0)
>>> robot.grab((1, 0)).objects, robot.carried
((1,), (1,))
>>> outcome = robot.undo()                     # an override: back to [0, 0], tree put back
>>> outcome.cell, robot.carried, robot.object_cells()[1]
((0, 0), (), (1, 0))
"""

from __future__ import annotations

from shared_autonomy.env.layout import Cell
from shared_autonomy.robot.backend import CellBackend, Motion, MoveOutcome, Spot, arrived


class GridBackend(CellBackend):
    """A backend whose motions take no time and always arrive exactly.

    Args:
        layout: a :class:`~shared_autonomy.env.Layout` or the name or path of one.
    """

    def _home(self) -> MoveOutcome:
        return arrived(Motion.HOME, self.layout.start)

    def _move(self, start: Cell, end: Cell, carrying: bool) -> MoveOutcome:
        return arrived(Motion.MOVE, end)

    def _undo(self, start: Cell, end: Cell, carrying: bool) -> MoveOutcome:
        return arrived(Motion.UNDO, start)

    def _grab(self, cell: Cell, objects: dict[int, Spot]) -> MoveOutcome:
        return arrived(Motion.GRAB, cell)

    def _release(self, cell: Cell, objects: dict[int, Spot]) -> MoveOutcome:
        return arrived(Motion.RELEASE, cell)
