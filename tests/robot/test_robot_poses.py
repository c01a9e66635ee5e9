"""Cells to poses: the rescaled band, its inverse, arcs, lines and placement spots."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared_autonomy.env import available_layouts, load_layout
from shared_autonomy.errors import ConfigError, LayoutError
from shared_autonomy.robot.poses import CellPoses, Workspace


def test_paper_band_by_hand() -> None:
    # Band 0.30–0.60 m cut into 4 rings of 0.075 m; 10 sectors of 18°, θ_mid = 1.5.
    poses = CellPoses(load_layout("paper"))
    assert poses.ring_width == pytest.approx(0.075)
    assert poses.radius(0) == pytest.approx(0.3375)
    assert poses.radius(3) == pytest.approx(0.5625)
    assert poses.angle_deg(-3) == pytest.approx(-81.0)
    assert poses.angle_deg(6) == pytest.approx(81.0)
    assert poses.radial_scale == pytest.approx(0.075 / 1.5)
    point = poses.position((2, 4), 0.1)
    angle = math.radians(45.0)
    assert point.tolist() == pytest.approx(
        [0.4875 * math.cos(angle), 0.4875 * math.sin(angle), 0.1]
    )


def test_heading_turns_the_band() -> None:
    poses = CellPoses(load_layout("paper"), Workspace(heading_deg=90.0))
    assert poses.angle_deg(-3) == pytest.approx(9.0)
    x, y, _ = poses.position((0, 1), 0.0)  # the sector just right of the middle: 81° from x
    assert math.degrees(math.atan2(y, x)) == pytest.approx(81.0)


@pytest.mark.parametrize("name", available_layouts())
def test_cell_of_inverts_position_on_every_cell(name: str) -> None:
    layout = load_layout(name)
    poses = CellPoses(layout)
    for index in range(layout.n_cells):
        cell = layout.cell_at(index)
        assert poses.cell_of(poses.position(cell, 0.2)) == cell


def test_cell_of_reads_footprints_and_clamps_outside_the_band() -> None:
    poses = CellPoses(load_layout("paper"))
    half_ring = 0.5 * poses.ring_width
    edge = poses.point(
        poses.radius(1) + 0.99 * half_ring, poses.angle(2) + 0.49 * poses.sector_width, 0
    )
    assert poses.cell_of(edge) == (1, 2)
    assert poses.cell_of(np.array([0.0, 0.0, 0.0])) == (0, 2)  # at the base: ring 0
    assert poses.cell_of(poses.point(2.0, poses.angle(6), 0.0)) == (3, 6)
    behind = poses.point(0.45, math.radians(180.0), 0.0)
    assert poses.cell_of(behind) in {(2, -3), (2, 6)}


def test_arc_follows_the_ring_with_bounded_spacing() -> None:
    poses = CellPoses(load_layout("paper"))
    path = poses.arc((2, 0), (2, -1), 0.15)
    points = np.array([p for p, _ in path])
    assert np.hypot(points[:, 0], points[:, 1]) == pytest.approx(np.full(len(path), 0.4875))
    assert points[:, 2] == pytest.approx(np.full(len(path), 0.15))
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    assert steps.max() <= poses.workspace.arc_step + 1e-12
    # a chord of 18° on a 0.4875 m circle
    assert steps.sum() == pytest.approx(0.4875 * math.radians(18.0), rel=1e-3)
    assert path[0][1] == pytest.approx(poses.angle(0))
    assert path[-1][1] == pytest.approx(poses.angle(-1))
    with pytest.raises(LayoutError, match="same r"):
        poses.arc((0, 0), (1, 0), 0.15)


def test_line_is_straight_and_keeps_the_direction() -> None:
    poses = CellPoses(load_layout("paper"))
    a, b = poses.position((0, 3), 0.15), poses.position((1, 3), 0.15)
    path = poses.line(a, b, poses.angle(3))
    points = np.array([p for p, _ in path])
    direction = (b - a) / np.linalg.norm(b - a)
    offsets = points - a
    assert np.linalg.norm(offsets - np.outer(offsets @ direction, direction), axis=1).max() < 1e-12
    assert {angle for _, angle in path} == {poses.angle(3)}


def test_approach_points_down_with_radial_fingers() -> None:
    rotation = CellPoses.approach_at(math.radians(30.0))
    assert rotation.T @ rotation == pytest.approx(np.eye(3))
    assert np.linalg.det(rotation) == pytest.approx(1.0)
    assert rotation[:, 2].tolist() == [0.0, 0.0, -1.0]
    assert rotation[:, 0] == pytest.approx(
        [math.cos(math.radians(30)), math.sin(math.radians(30)), 0]
    )


@pytest.mark.parametrize("name", available_layouts())
def test_slots_are_distinct_inside_the_cell(name: str) -> None:
    layout = load_layout(name)
    poses = CellPoses(layout)
    storage = layout.storage
    spots = [poses.slot(storage, k, 0.0) for k in range(len(layout.objects))]
    assert {poses.cell_of(s) for s in spots} == {storage}
    distinct = {tuple(np.round(s, 9)) for s in spots}
    capacity = len({tuple(np.round(poses.slot(storage, k, 0.0), 9)) for k in range(50)})
    assert len(distinct) == min(len(spots), capacity)


def test_workspace_rejects_inconsistent_settings() -> None:
    with pytest.raises(ConfigError, match="max_reach"):
        Workspace(min_reach=0.5, max_reach=0.4)
    with pytest.raises(ConfigError, match="travel_height"):
        Workspace(grasp_height=0.2, travel_height=0.1)
    for heading in (float("nan"), float("inf")):  # NaN made commands of invalid JSON
        with pytest.raises(ConfigError, match="'heading_deg'"):
            Workspace(heading_deg=heading)
    with pytest.raises(LayoutError, match="outside layout"):
        CellPoses(load_layout("paper")).position((4, 0), 0.1)
