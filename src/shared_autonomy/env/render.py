"""Drawing the polar cell world: an RGB image (numpy only) and a text view.

The machine's base is at the centre of the band; sector θ sits at angle
``90° + (θ − θ_mid) · width``, so ``L`` (θ + 1) turns counter-clockwise, to the viewer's left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.env.layout import Layout
from shared_autonomy.env.world import WorldState, WorldTables

_BACKGROUND = (255, 255, 255)
_CELL_A = (236, 239, 241)
_CELL_B = (220, 226, 230)
_OBJECT = (46, 125, 50)
_STORAGE = (141, 110, 99)
_EFFECTOR = (211, 47, 47)
_LOADED = (27, 94, 32)


@dataclass(frozen=True, eq=False)
class _PixelMap:
    cell: NDArray[np.int64]
    """Cell index under each pixel, −1 outside the band, ``(H, W)``."""
    centre_distance: NDArray[np.float64]
    """Distance from each pixel to its cell's centre, in units of the ring width."""


@lru_cache(maxsize=16)
def _pixel_map(layout: Layout, size: int) -> _PixelMap:
    g = layout.geometry
    width = math.radians(g.sector_width_deg)
    mid = (layout.sectors[0] + layout.sectors[1]) / 2.0
    outer = g.inner_radius + layout.rings * g.ring_width
    # The band's extent: its corners and any axis crossing inside its angular span.
    lo = math.pi / 2 + (layout.sectors[0] - 0.5 - mid) * width
    hi = math.pi / 2 + (layout.sectors[1] + 0.5 - mid) * width
    angles = [*np.linspace(lo, hi, 181)]
    xs = [rho * math.cos(a) for a in angles for rho in (g.inner_radius, outer)]
    ys = [rho * math.sin(a) for a in angles for rho in (g.inner_radius, outer)]
    x0, x1, y0, y1 = min(xs), max(xs), min(ys), max(ys)
    margin = 0.04 * max(x1 - x0, y1 - y0)
    span = max(x1 - x0, y1 - y0) + 2 * margin
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    pixels = (np.arange(size) + 0.5) / size
    x = cx - span / 2 + pixels[None, :] * span
    y = cy + span / 2 - pixels[:, None] * span
    rho = np.hypot(x, y)
    phi = np.arctan2(y, x)
    ring = np.floor((rho - g.inner_radius) / g.ring_width).astype(np.int64)
    # The angle from the band's centre line (straight up), in (−π, π]: arctan2's own range
    # would cut a band wider than 180° at the negative x axis (its far sectors never drawn).
    from_centre = phi - math.pi / 2
    from_centre = np.where(from_centre <= -math.pi, from_centre + 2 * math.pi, from_centre)
    offset = from_centre / width + mid
    sector = np.round(offset).astype(np.int64)
    inside = (
        (ring >= 0)
        & (ring < layout.rings)
        & (sector >= layout.sectors[0])
        & (sector <= layout.sectors[1])
    )
    cell = np.where(inside, ring * layout.n_sectors + (sector - layout.sectors[0]), -1)
    centre_rho = g.inner_radius + (ring + 0.5) * g.ring_width
    centre_phi = math.pi / 2 + (sector - mid) * width
    distance = (
        np.hypot(x - centre_rho * np.cos(centre_phi), y - centre_rho * np.sin(centre_phi))
        / g.ring_width
    )
    return _PixelMap(cell=cell, centre_distance=distance)


def render_rgb(
    tables: WorldTables, state: WorldState, row: int = 0, size: int = 320
) -> NDArray[np.uint8]:
    """A ``(size, size, 3)`` uint8 picture of copy ``row``: cells, objects, storage, effector."""
    layout = tables.layout
    pixels = _pixel_map(layout, size)
    image = np.empty((size, size, 3), dtype=np.uint8)
    image[...] = _BACKGROUND
    inside = pixels.cell >= 0
    r_idx, s_idx = np.divmod(np.maximum(pixels.cell, 0), layout.n_sectors)
    checker = (r_idx + s_idx) % 2 == 0
    image[inside & checker] = _CELL_A
    image[inside & ~checker] = _CELL_B
    near = pixels.centre_distance
    for k in np.flatnonzero(state.on_ground[row]):
        image[(pixels.cell == tables.goal_cells[k]) & (near < 0.3)] = _OBJECT
    image[(pixels.cell == tables.storage) & (near < 0.38)] = _STORAGE
    here = pixels.cell == state.cell[row]
    image[here & (near > 0.16) & (near < 0.26)] = _EFFECTOR
    if state.carried[row] > 0:
        image[here & (near <= 0.16)] = _LOADED
    return image


def render_text(tables: WorldTables, state: WorldState, row: int = 0) -> str:
    """The world as text: outer ring on top, θ decreasing to the right (L is to the left).

    ``@`` end-effector, ``T`` standing object, ``S`` storage, ``.`` empty cell.
    """
    layout = tables.layout
    standing = {int(tables.goal_cells[k]) for k in np.flatnonzero(state.on_ground[row])}
    thetas = range(layout.sectors[1], layout.sectors[0] - 1, -1)
    lines = [" θ  " + "".join(f"{t:>3}" for t in thetas)]
    for r in range(layout.rings - 1, -1, -1):
        marks = []
        for t in thetas:
            index = layout.cell_index((r, t))
            if index == state.cell[row]:
                marks.append("@")
            elif index in standing:
                marks.append("T")
            elif index == tables.storage:
                marks.append("S")
            else:
                marks.append(".")
        lines.append(f"r{r}  " + "".join(f"{m:>3}" for m in marks))
    r, t = tables.cells[state.cell[row]]
    lines.append(
        f"at [{r}, {t}] · carrying {state.carried[row]}/{layout.capacity}"
        f" · stored {state.stored[row]}/{tables.n_objects}"
        f" · step {state.steps[row]} · {state.elapsed[row]:.1f} s"
    )
    return "\n".join(lines)
