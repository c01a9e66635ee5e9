"""Cells to Cartesian end-effector poses: the hand-off from the cell world to the arm (Block V).

The cell world is a polar band around the machine's base (paper §5.1, Figure 6(a)): ring
``r`` between the minimum and the maximum reach, sector ``θ`` an angular slice. A robot arm
has its own reach, so the band is **rescaled** onto the arm's workspace:

* **radius** — the layout's band ``[inner_radius, inner_radius + rings·ring_width]`` maps
  affinely onto ``[min_reach, max_reach]`` of :class:`Workspace`, so every ring keeps its
  share of the band; the target of a cell is the centre line of its ring,
  ``ρ(r) = min_reach + (r + ½)·(max_reach − min_reach)/rings``;
* **angle** — sector widths are kept as they are (angles need no rescaling), and the band is
  centred on the workspace's heading: ``φ(θ) = heading + (θ − θ_mid)·sector_width`` with
  ``θ_mid`` the middle of the layout's sector range. ``L`` (θ + 1) turns counter-clockwise
  seen from above;
* **height** — the end-effector travels empty at ``travel_height``, carries at the higher
  ``carry_height`` (so a carried object clears those still standing) and grabs or releases at
  ``grasp_height``.

Option O1 moves along a ring follow the **envelope of manipulation**, the circular arc
through the cells' key points (:meth:`CellPoses.arc`); radial moves go straight
(:meth:`CellPoses.line`). The inverse, :meth:`CellPoses.cell_of`, reads the cell a measured
end-effector position lies in, so a physical backend reports the cell it really reached.

>>> from shared_autonomy.env import load_layout
>>> poses = CellPoses(load_layout("paper"))
>>> [round(poses.radius(r), 4) for r in range(4)]           # ring centres, m
[0.3375, 0.4125, 0.4875, 0.5625]
>>> [round(poses.angle_deg(t), 1) for t in (-3, 0, 1, 6)]   # sector centres, degrees
[-81.0, -27.0, -9.0, 81.0]
>>> point = poses.position((1, 0), poses.workspace.travel_height)
>>> point.round(4).tolist(), poses.cell_of(point)
([0.3675, -0.1873, 0.15], (1, 0))
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.env.layout import Cell, Layout
from shared_autonomy.errors import ConfigError, LayoutError

Vector = NDArray[np.float64]


@dataclass(frozen=True)
class Workspace:
    """Where the cell band sits in front of the arm, m and degrees.

    Defaults fit the Kinova Jaco's reach (90 cm arm, hand pointing down): the band spans
    30–60 cm from the base axis, where every layout cell is reachable with the hand vertical
    at grasp height and the arm well away from its singularities.
    """

    min_reach: float = 0.30
    """Horizontal distance of the band's inner edge (ring 0) from the base axis, m."""
    max_reach: float = 0.60
    """Horizontal distance of the band's outer edge from the base axis, m."""
    heading_deg: float = 0.0
    """Direction of the band's middle sector, degrees counter-clockwise from the world x axis."""
    travel_height: float = 0.15
    """Height of the end-effector point while moving empty-handed, m above the floor."""
    carry_height: float = 0.20
    """Height of the end-effector point while carrying, m (a carried object clears the rest)."""
    grasp_height: float = 0.06
    """Height of the end-effector point when it grabs or releases an object, m."""
    arc_step: float = 0.01
    """Spacing of the Cartesian waypoints interpolated along a path, m."""
    slot_spacing: float = 0.045
    """Distance between the spots objects are released at inside one cell, m."""

    def __post_init__(self) -> None:
        checks = (
            ("min_reach", self.min_reach > 0),
            ("max_reach", self.max_reach > self.min_reach),
            ("travel_height", self.travel_height > self.grasp_height),
            ("carry_height", self.carry_height >= self.travel_height),
            ("grasp_height", self.grasp_height > 0),
            ("arc_step", self.arc_step > 0),
            ("slot_spacing", self.slot_spacing > 0),
            ("heading_deg", True),  # any direction, but a number (NaN made invalid JSON)
        )
        for name, ok in checks:
            value = getattr(self, name)
            if not (math.isfinite(value) and ok):
                raise ConfigError(
                    f"Workspace field {name!r} = {value} is out of range: need 0 < min_reach < "
                    "max_reach, 0 < grasp_height < travel_height <= carry_height and positive "
                    "arc_step and slot_spacing"
                )


@dataclass(frozen=True)
class CellPoses:
    """The mapping between the cells of ``layout`` and points of the arm's workspace."""

    layout: Layout
    workspace: Workspace = field(default_factory=Workspace)

    @property
    def ring_width(self) -> float:
        """Radial width of one ring in the workspace, m."""
        return (self.workspace.max_reach - self.workspace.min_reach) / self.layout.rings

    @property
    def sector_width(self) -> float:
        """Angular width of one sector, radians (the layout's, unscaled)."""
        return math.radians(self.layout.geometry.sector_width_deg)

    @property
    def radial_scale(self) -> float:
        """Workspace metres per layout metre along the radius."""
        return self.ring_width / self.layout.geometry.ring_width

    def radius(self, r: float) -> float:
        """Horizontal distance of ring ``r``'s centre line from the base axis, m."""
        return self.workspace.min_reach + (r + 0.5) * self.ring_width

    def angle(self, theta: float) -> float:
        """Direction of sector ``θ``'s centre, radians counter-clockwise from the x axis."""
        lo, hi = self.layout.sectors
        middle = 0.5 * (lo + hi)
        return math.radians(self.workspace.heading_deg) + (theta - middle) * self.sector_width

    def angle_deg(self, theta: float) -> float:
        """:meth:`angle` in degrees."""
        return math.degrees(self.angle(theta))

    def point(self, radius: float, angle: float, height: float) -> Vector:
        """The Cartesian point at polar coordinates ``(radius, angle)`` and ``height``."""
        return np.array([radius * math.cos(angle), radius * math.sin(angle), height])

    def position(self, cell: Cell, height: float) -> Vector:
        """The key point of ``cell`` (centre of its ring and sector) at ``height``, m."""
        self._check(cell)
        return self.point(self.radius(cell[0]), self.angle(cell[1]), height)

    def cell_of(self, point: Vector) -> Cell:
        """The cell whose footprint contains the horizontal position of ``point``.

        Points outside the band are clamped to the nearest ring and sector, so the answer is
        always a cell of the layout.
        """
        radius = math.hypot(float(point[0]), float(point[1]))
        lo, hi = self.layout.sectors
        ring = math.floor((radius - self.workspace.min_reach) / self.ring_width)
        direction = math.atan2(float(point[1]), float(point[0]))
        offset = direction - math.radians(self.workspace.heading_deg)
        offset = (offset + math.pi) % (2 * math.pi) - math.pi
        theta = math.floor(offset / self.sector_width + 0.5 * (lo + hi) + 0.5)
        return (min(max(ring, 0), self.layout.rings - 1), min(max(theta, lo), hi))

    def approach(self, cell: Cell) -> NDArray[np.float64]:
        """Orientation of the hand above ``cell``: pointing down, fingers' x axis radial.

        Columns are the end-effector frame's axes in world coordinates; the approach axis
        (z) points at the floor.
        """
        self._check(cell)
        return self.approach_at(self.angle(cell[1]))

    @staticmethod
    def approach_at(angle: float) -> NDArray[np.float64]:
        """Hand-down orientation whose x axis points along direction ``angle``."""
        c, s = math.cos(angle), math.sin(angle)
        return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])

    def arc(self, start: Cell, end: Cell, height: float) -> list[tuple[Vector, float]]:
        """Waypoints of an O1 move along ring ``start[0]``: the envelope arc between the cells.

        Returns ``(point, angle)`` pairs from ``start`` to ``end`` inclusive, spaced at most
        ``workspace.arc_step`` apart along the arc; ``angle`` is the direction the hand's x
        axis takes there (radial, so the hand turns with the arc).

        >>> from shared_autonomy.env import load_layout
        >>> poses = CellPoses(load_layout("paper"))
        >>> path = poses.arc((0, 0), (0, 1), poses.workspace.travel_height)
        >>> len(path), bool(np.allclose(path[-1][0], poses.position((0, 1), 0.15)))
        (12, True)
        """
        self._check(start)
        self._check(end)
        if start[0] != end[0]:
            raise LayoutError(
                f"arc from {list(start)} to {list(end)}: an envelope arc stays on one ring; "
                "give two cells with the same r"
            )
        radius = self.radius(start[0])
        a0, a1 = self.angle(start[1]), self.angle(end[1])
        count = max(1, math.ceil(radius * abs(a1 - a0) / self.workspace.arc_step))
        return [(self.point(radius, a, height), a) for a in np.linspace(a0, a1, count + 1).tolist()]

    def line(self, start: Vector, end: Vector, angle: float) -> list[tuple[Vector, float]]:
        """Waypoints of a straight move from ``start`` to ``end`` with a fixed hand direction.

        >>> from shared_autonomy.env import load_layout
        >>> poses = CellPoses(load_layout("paper"))
        >>> a = poses.position((0, 0), 0.15)
        >>> path = poses.line(a, a + [0.0, 0.0, -0.09], 0.0)
        >>> len(path), path[-1][0].round(3).tolist()[2]
        (10, 0.06)
        """
        count = max(1, math.ceil(float(np.linalg.norm(end - start)) / self.workspace.arc_step))
        return [
            (start + (end - start) * u, angle) for u in np.linspace(0.0, 1.0, count + 1).tolist()
        ]

    def slot(self, cell: Cell, k: int, height: float) -> Vector:
        """Where the ``k``-th object released in ``cell`` goes.

        Spots lie on a grid of ``workspace.slot_spacing`` centred on the key point, every
        spot's centre inside the cell, taken nearest-first (the centre, then its neighbours);
        past the last spot the sequence starts over.

        >>> from shared_autonomy.env import load_layout
        >>> poses = CellPoses(load_layout("paper"))
        >>> spots = [poses.slot((0, -2), k, 0.0) for k in range(4)]
        >>> bool(np.allclose(spots[0], poses.position((0, -2), 0.0)))
        True
        >>> [round(float(np.linalg.norm(s - spots[0])), 3) for s in spots]
        [0.0, 0.045, 0.045, 0.0]
        >>> {poses.cell_of(s) for s in spots}
        {(0, -2)}
        """
        spots = self._spots(cell)
        row, col = spots[k % len(spots)]
        spacing, radius = self.workspace.slot_spacing, self.radius(cell[0])
        angle = self.angle(cell[1]) + col * spacing / radius
        return self.point(radius + row * spacing, angle, height)

    def spots(self, cell: Cell) -> int:
        """How many objects ``cell`` holds side by side (:meth:`slot`'s spots).

        >>> from shared_autonomy.env import load_layout
        >>> CellPoses(load_layout("paper")).spots((0, -2))
        3
        """
        return len(self._spots(cell))

    def check_storage(self) -> None:
        """Refuse a layout whose storage cell cannot hold all its objects side by side (the
        simulated arm would drop them on one another, and its count of stored objects diverge
        from the cell world's).

        >>> from shared_autonomy.env import load_layout
        >>> CellPoses(load_layout("paper")).check_storage()
        >>> CellPoses(load_layout("wide")).check_storage()
        Traceback (most recent call last):
        ...
        shared_autonomy.errors.LayoutError: layout 'wide': its storage cell [0, -5] holds 1 ...
        """
        layout = self.layout
        held = self.spots(layout.storage)
        if held < len(layout.objects):
            raise LayoutError(
                f"layout {layout.name!r}: its storage cell {list(layout.storage)} holds {held} "
                f"object(s) side by side at the arm's slot spacing {self.workspace.slot_spacing} "
                f"m, and the layout has {len(layout.objects)}: the simulated arm would drop them "
                "on one another. Use robot = 'grid' for this layout, put the storage on a "
                "further ring, or give a smaller Workspace.slot_spacing"
            )

    def _spots(self, cell: Cell) -> list[tuple[int, int]]:
        self._check(cell)
        spacing = self.workspace.slot_spacing
        radius = self.radius(cell[0])
        across = int(0.5 * radius * self.sector_width / spacing - 1e-9)
        deep = int(0.5 * self.ring_width / spacing - 1e-9)
        return sorted(
            ((row, col) for row in range(-deep, deep + 1) for col in range(-across, across + 1)),
            key=lambda rc: (rc[0] ** 2 + rc[1] ** 2, abs(rc[0]), -rc[1], -rc[0]),
        )

    def _check(self, cell: Cell) -> None:
        if not self.layout.contains(cell):
            raise LayoutError(
                f"cell {list(cell)} is outside layout {self.layout.name!r}: r must be in "
                f"0..{self.layout.rings - 1} and θ in {self.layout.sectors[0]}.."
                f"{self.layout.sectors[1]}"
            )
