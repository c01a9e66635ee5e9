"""Grasping in the simulated Jaco: an object is held by switching a weld constraint on.

The robust choice over friction grasps: when the fingers have closed with the object between
them, the weld between the hand and the object (one per object, built off by
:func:`~shared_autonomy.robot.scene.build_scene`) is set to the object's current pose in the
hand's frame and switched on, and the object stops colliding (the hand holds it through the
weld). Releasing switches the weld off and the object falls back under contact, settling on
the floor.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from shared_autonomy.robot.jaco_config import JacoConfig
from shared_autonomy.robot.scene import OBJECT_BITS, SceneIds


class WeldGrasp:
    """Attach and detach the objects of one simulation.

    Args:
        mj: the ``mujoco`` module.
        model: the compiled ``mujoco.MjModel`` (its weld data is written).
        data: the ``mujoco.MjData`` of the simulation.
        ids: the scene's indices.
        settings: ``grasp_radius`` and ``object_height`` are read.
    """

    def __init__(self, mj: Any, model: Any, data: Any, ids: SceneIds, settings: JacoConfig) -> None:
        self._mj, self.model, self.data = mj, model, data
        self.ids, self.settings = ids, settings

    def attach(self, k: int) -> bool:
        """Weld object ``k`` to the hand where it is now, if it lies between the fingers.

        "Between the fingers" is checked in the grip point's frame: the object's axis within
        ``grasp_radius`` of the hand's axis, its centre within half its height of the grip
        point along it. Returns whether the weld engaged.
        """
        mj, model, data = self._mj, self.model, self.data
        site_rot = data.site_xmat[self.ids.site].reshape(3, 3)
        offset = site_rot.T @ (data.xpos[self.ids.object_body[k]] - data.site_xpos[self.ids.site])
        across = math.hypot(float(offset[0]), float(offset[1]))
        if (
            across > self.settings.grasp_radius
            or abs(offset[2]) > 0.5 * self.settings.object_height
        ):
            return False
        hand_rot = data.xmat[self.ids.hand].reshape(3, 3)
        relative = hand_rot.T @ (data.xpos[self.ids.object_body[k]] - data.xpos[self.ids.hand])
        hand_inverse = np.empty(4)
        mj.mju_negQuat(hand_inverse, data.xquat[self.ids.hand])
        relative_quat = np.empty(4)
        mj.mju_mulQuat(relative_quat, hand_inverse, data.xquat[self.ids.object_body[k]])
        eq = self.ids.weld[k]
        model.eq_data[eq, 0:3] = 0.0  # anchor at the object's origin
        model.eq_data[eq, 3:6] = relative  # the object's pose in the hand's frame
        model.eq_data[eq, 6:10] = relative_quat
        model.eq_data[eq, 10] = 1.0  # torque scale
        data.eq_active[eq] = 1
        self._collide(k, False)
        return True

    def detach(self, k: int) -> None:
        """Let go of object ``k``: the weld off, the object colliding again."""
        self.data.eq_active[self.ids.weld[k]] = 0
        self._collide(k, True)

    def _collide(self, k: int, on: bool) -> None:
        geom = self.ids.object_geom[k]
        bits = OBJECT_BITS if on else (0, 0)
        self.model.geom_contype[geom], self.model.geom_conaffinity[geom] = bits
