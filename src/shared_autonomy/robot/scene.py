"""The MuJoCo scene of the simulated Kinova Jaco: the MJCF built as an ``MjSpec``.

* **Arm and hand** — the Jaco arm and three-finger hand as shipped in the ``dm-control``
  wheel (``dm_control/third_party/kinova/jaco_arm.xml`` and ``jaco_hand.xml``, loaded from
  the installed package at run time and joined with ``MjSpec.attach``), every link
  gravity-compensated, integrated implicitly.
* **Servos** — a position and a velocity servo on every arm joint (PD tracking of the
  reference position and velocity), a position servo on every finger.
* **The world** — a floor, the cell band drawn on it in thin lines, a storage pad, one
  small cylinder per object cell (free joint) with a weld to the hand that starts off, and
  an overview camera. Objects collide with the floor and with each other, never with the
  arm; the floor collides with both.

:class:`SceneIds` looks up, once, the model indices the backend drives and reads.

>>> ARM_JOINTS[0], FINGER_JOINTS[0], GRIP_SITE
('joint_1', 'hand/finger_1', 'hand/gripsite')
"""

from __future__ import annotations

import importlib.util
import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.errors import DependencyNotInstalled
from shared_autonomy.robot._optional import require
from shared_autonomy.robot.jaco_config import JacoConfig
from shared_autonomy.robot.poses import CellPoses

Vector = NDArray[np.float64]
Indices = NDArray[np.int64]

ARM_JOINTS = tuple(f"joint_{i}" for i in range(1, 7))
"""The Jaco's six arm joints, base to wrist."""
FINGER_JOINTS = tuple(f"hand/finger_{i}" for i in range(1, 4))
"""The three finger joints of the hand."""
GRIP_SITE = "hand/gripsite"
"""The end-effector point: between the fingers, on the hand's axis."""
HAND_BODY = "hand/hand"
CLEARANCE_BODIES = (
    "b_3",
    "b_4",
    "b_5",
    "b_6",
    HAND_BODY,
    *(f"hand/b_finger_tip_{i}" for i in (1, 2, 3)),
)
"""Bodies the IK keeps above the floor."""

_FLOOR_BITS = (1, 5)  # contype, conaffinity: collides with the arm (1) and objects (4)
OBJECT_BITS = (4, 4)
"""contype, conaffinity of an object on the floor: the floor and other objects, never the arm."""


def kinova_assets() -> Path:
    """Folder of the Jaco MJCF files inside the installed ``dm-control`` package.

    Raises:
        DependencyNotInstalled: ``dm-control`` is not installed, or lacks the Jaco files.
    """
    spec = importlib.util.find_spec("dm_control")
    if spec is None or not spec.submodule_search_locations:
        raise DependencyNotInstalled(
            "dm-control (the Kinova Jaco model of backend 'mujoco')", "robot"
        )
    folder = Path(next(iter(spec.submodule_search_locations))) / "third_party" / "kinova"
    if not (folder / "jaco_arm.xml").is_file():
        raise DependencyNotInstalled(
            "dm-control's Kinova Jaco model", "robot", detail=f"{folder}/jaco_arm.xml is missing"
        )
    return folder


def build_scene(poses: CellPoses, settings: JacoConfig) -> Any:
    """The ``mujoco.MjSpec`` of the scene: arm and hand, floor, band, objects, storage.

    Raises:
        DependencyNotInstalled: ``mujoco`` or ``dm-control`` is not installed.
    """
    mj = require("mujoco")
    spec = _arm_and_hand(mj, poses, settings)
    world = spec.worldbody
    floor = world.add_geom(
        name="floor",
        type=mj.mjtGeom.mjGEOM_PLANE,
        size=[3.0, 3.0, 0.05],
        rgba=[0.55, 0.6, 0.5, 1.0],
    )
    floor.contype, floor.conaffinity = _FLOOR_BITS
    world.add_light(pos=[0.0, 0.0, 2.0], dir=[0.0, 0.0, -1.0], diffuse=[0.7, 0.7, 0.7])
    world.add_light(pos=[0.6, -1.0, 1.5], dir=[-0.3, 0.6, -0.7], diffuse=[0.4, 0.4, 0.4])
    _draw_band(mj, world, poses)
    _add_storage(mj, world, poses)
    _add_objects(mj, spec, poses, settings)
    _add_servos(mj, spec, settings)
    _add_camera(mj, world, poses)
    return spec


def _arm_and_hand(mj: Any, poses: CellPoses, settings: JacoConfig) -> Any:
    """The spec of the arm with the hand on its wrist, and the physics and visual options."""
    folder = kinova_assets()
    spec = mj.MjSpec.from_file(str(folder / "jaco_arm.xml"))
    hand = mj.MjSpec.from_file(str(folder / "jaco_hand.xml"))
    spec.attach(hand, site=spec.site("wristsite"), prefix="hand/")
    spec.modelname = f"jaco_{poses.layout.name}"
    spec.option.timestep = settings.timestep
    spec.option.integrator = mj.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.global_.offwidth = max(640, settings.image_width)
    spec.visual.global_.offheight = max(480, settings.image_height)
    if not settings.shadows:
        spec.visual.quality.shadowsize = 0
        spec.visual.quality.offsamples = 0
    for body in spec.bodies:
        if body.name not in ("world", ""):
            body.gravcomp = 1.0
    return spec


def _add_storage(mj: Any, world: Any, poses: CellPoses) -> None:
    """A tile over the storage cell's footprint (visual only)."""
    storage = poses.layout.storage
    facing = poses.angle(storage[1])
    pad = world.add_geom(
        name="storage",
        type=mj.mjtGeom.mjGEOM_BOX,
        pos=poses.position(storage, 0.001).tolist(),
        quat=[math.cos(0.5 * facing), 0.0, 0.0, math.sin(0.5 * facing)],
        size=[
            0.45 * poses.ring_width,
            0.45 * poses.radius(storage[0]) * poses.sector_width,
            0.001,
        ],
        rgba=[0.85, 0.65, 0.2, 1.0],
    )
    pad.contype = pad.conaffinity = 0


def _add_objects(mj: Any, spec: Any, poses: CellPoses, settings: JacoConfig) -> None:
    """A free cylinder standing on every object cell, and its (inactive) weld to the hand."""
    world = spec.worldbody
    half = 0.5 * settings.object_height
    for k, cell in enumerate(poses.layout.objects):
        body = world.add_body(name=f"object_{k}", pos=poses.position(cell, half).tolist())
        body.add_freejoint(name=f"object_{k}")
        geom = body.add_geom(
            name=f"object_{k}",
            type=mj.mjtGeom.mjGEOM_CYLINDER,
            size=[settings.object_radius, half, 0.0],
            mass=settings.object_mass,
            rgba=[0.45, 0.3, 0.15, 1.0],
            condim=4,
            friction=[1.0, 0.01, 0.001],
        )
        geom.contype, geom.conaffinity = OBJECT_BITS
        weld = spec.add_equality(
            name=f"grasp_{k}",
            type=mj.mjtEq.mjEQ_WELD,
            objtype=mj.mjtObj.mjOBJ_BODY,
            name1=HAND_BODY,
            name2=f"object_{k}",
            active=False,
        )
        weld.solref = [0.01, 1.0]


def _add_camera(mj: Any, world: Any, poses: CellPoses) -> None:
    """The overview camera, behind and above the arm, looking at the band's centre."""
    centre = poses.point(
        0.5 * (poses.workspace.min_reach + poses.workspace.max_reach),
        math.radians(poses.workspace.heading_deg),
        0.0,
    )
    heading = math.radians(poses.workspace.heading_deg)
    eye = centre + np.array(
        [
            -1.05 * math.cos(heading) + 0.35 * math.sin(heading),
            -1.05 * math.sin(heading) - 0.35 * math.cos(heading),
            1.1,
        ]
    )
    world.add_camera(
        name="overview", pos=eye.tolist(), quat=_look_at(mj, eye, centre).tolist(), fovy=50.0
    )


def _look_at(mj: Any, eye: Vector, target: Vector) -> Vector:
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    quat = np.empty(4)
    mj.mju_mat2Quat(quat, np.column_stack([right, up, -forward]).reshape(9))
    return quat


def _draw_band(mj: Any, world: Any, poses: CellPoses) -> None:
    """Thin visual lines on the floor: ring boundaries (arcs) and sector boundaries."""
    layout = poses.layout
    lo, hi = layout.sectors
    colour = [0.95, 0.95, 0.95, 1.0]
    edges = [poses.workspace.min_reach + i * poses.ring_width for i in range(layout.rings + 1)]
    a0, a1 = poses.angle(lo - 0.5), poses.angle(hi + 0.5)
    for radius in edges:
        count = max(2, math.ceil(radius * (a1 - a0) / 0.03))
        angles = np.linspace(a0, a1, count + 1)
        for u, v in itertools.pairwise(angles.tolist()):
            p, q = poses.point(radius, u, 0.0005), poses.point(radius, v, 0.0005)
            _line(mj, world, p, q, colour)
    for t in range(lo, hi + 2):
        angle = poses.angle(t - 0.5)
        _line(
            mj,
            world,
            poses.point(edges[0], angle, 0.0005),
            poses.point(edges[-1], angle, 0.0005),
            colour,
        )


def _line(mj: Any, world: Any, p: Vector, q: Vector, rgba: list[float]) -> None:
    geom = world.add_geom(
        type=mj.mjtGeom.mjGEOM_CAPSULE,
        fromto=[*p.tolist(), *q.tolist()],
        size=[0.002, 0, 0],
        rgba=rgba,
    )
    geom.contype = geom.conaffinity = 0
    geom.group = 1


def _add_servos(mj: Any, spec: Any, settings: JacoConfig) -> None:
    """A position and a velocity servo per arm joint; a position servo per finger."""
    gains = [(settings.kp_large, settings.kv_large)] * 3 + [
        (settings.kp_small, settings.kv_small)
    ] * 3
    for joint, (kp, _) in zip(ARM_JOINTS, gains, strict=True):
        _servo(mj, spec, f"{joint}/position", joint, kp, 0.0)
    for joint, (_, kv) in zip(ARM_JOINTS, gains, strict=True):
        _servo(mj, spec, f"{joint}/velocity", joint, 0.0, kv)
    for joint in FINGER_JOINTS:
        _servo(mj, spec, f"{joint}/position", joint, settings.kp_finger, settings.kv_finger)


def _servo(mj: Any, spec: Any, name: str, joint: str, kp: float, kv: float) -> None:
    actuator = spec.add_actuator(name=name, target=joint)
    actuator.trntype = mj.mjtTrn.mjTRN_JOINT
    actuator.gaintype = mj.mjtGain.mjGAIN_FIXED
    actuator.biastype = mj.mjtBias.mjBIAS_AFFINE
    gain = np.zeros(10)
    bias = np.zeros(10)
    if kp > 0:  # force = kp (ctrl − q) − kv q̇
        gain[0], bias[1], bias[2] = kp, -kp, -kv
    else:  # force = kv (ctrl − q̇)
        gain[0], bias[2] = kv, -kv
    actuator.gainprm = gain.tolist()
    actuator.biasprm = bias.tolist()


@dataclass(frozen=True, eq=False)
class SceneIds:
    """Indices, in the compiled model, of everything the backend drives or reads."""

    arm_qpos: Indices
    """``qpos`` addresses of the six arm joints."""
    arm_dofs: Indices
    """``qvel`` addresses of the six arm joints."""
    finger_qpos: Indices
    """``qpos`` addresses of the three finger joints."""
    position_ctrl: Indices
    """Actuators of the arm's position servos."""
    velocity_ctrl: Indices
    """Actuators of the arm's velocity servos."""
    finger_ctrl: Indices
    """Actuators of the fingers' position servos."""
    site: int
    """The grip site."""
    hand: int
    """The hand body (the welds' first body)."""
    object_body: Indices
    """Body of every object, ``layout.objects`` order."""
    object_geom: Indices
    """Cylinder geom of every object."""
    object_qpos: Indices
    """``qpos`` address of every object's free joint (7 numbers each)."""
    object_dof: Indices
    """``qvel`` address of every object's free joint (6 numbers each)."""
    weld: Indices
    """Weld equality holding every object in the hand."""

    @classmethod
    def of(cls, model: Any, n_objects: int) -> SceneIds:
        """Look the indices up by the names :func:`build_scene` gave."""

        def ids(kind: Any, names: list[str], field: str = "id") -> Indices:
            return np.array([int(np.ravel(getattr(kind(name), field))[0]) for name in names])

        objects = [f"object_{k}" for k in range(n_objects)]
        return cls(
            arm_qpos=ids(model.joint, list(ARM_JOINTS), "qposadr"),
            arm_dofs=ids(model.joint, list(ARM_JOINTS), "dofadr"),
            finger_qpos=ids(model.joint, list(FINGER_JOINTS), "qposadr"),
            position_ctrl=ids(model.actuator, [f"{j}/position" for j in ARM_JOINTS]),
            velocity_ctrl=ids(model.actuator, [f"{j}/velocity" for j in ARM_JOINTS]),
            finger_ctrl=ids(model.actuator, [f"{j}/position" for j in FINGER_JOINTS]),
            site=int(model.site(GRIP_SITE).id),
            hand=int(model.body(HAND_BODY).id),
            object_body=ids(model.body, objects),
            object_geom=ids(model.geom, objects),
            object_qpos=ids(model.joint, objects, "qposadr"),
            object_dof=ids(model.joint, objects, "dofadr"),
            weld=ids(model.equality, [f"grasp_{k}" for k in range(n_objects)]),
        )
