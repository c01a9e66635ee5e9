"""Simulation, control and grasping settings of the simulated Kinova Jaco.

One frozen dataclass, :class:`JacoConfig`, read by the scene builder
(:mod:`~shared_autonomy.robot.scene`: time step, servo gains, object size, frame size) and
by the backend (:mod:`~shared_autonomy.robot.mujoco_jaco`: speed and joint limits,
settling, reach and grasp tolerances). Defaults are those the backend's tests reach every
cell of the paper's layout with.

>>> settings = JacoConfig()
>>> settings.substeps, settings.reach_tolerance       # 5 physics steps per servo update
(5, 0.005)
>>> JacoConfig(control_period=0.003)  # doctest: +ELLIPSIS
Traceback (most recent call last):
    ...
shared_autonomy.errors.ConfigError: JacoConfig: control_period = 0.003 must be a positive ...
"""

from __future__ import annotations

from dataclasses import dataclass, field

from shared_autonomy.errors import ConfigError
from shared_autonomy.robot.ik import IkConfig
from shared_autonomy.robot.trajectory import JointLimits


@dataclass(frozen=True)
class JacoConfig:
    """Simulation, control and grasping settings of :class:`MujocoJacoBackend`."""

    timestep: float = 0.002
    """Physics step, s."""
    control_period: float = 0.01
    """Period of the servo references (a whole number of physics steps), s."""
    kp_large: float = 3000.0
    """Position gain of joints 1–3, N·m/rad (stiff enough to beat their 2 N·m friction)."""
    kv_large: float = 200.0
    """Velocity gain of joints 1–3, N·m·s/rad (about critical with their armature)."""
    kp_small: float = 1000.0
    """Position gain of joints 4–6, N·m/rad."""
    kv_small: float = 80.0
    """Velocity gain of joints 4–6, N·m·s/rad."""
    kp_finger: float = 5.0
    """Position gain of the finger joints, N·m/rad."""
    kv_finger: float = 0.3
    """Velocity gain of the finger joints, N·m·s/rad."""
    finger_open: float = 0.25
    """Finger joint angle of an open hand, rad."""
    finger_closed: float = 1.0
    """Finger joint angle closed around an object, rad."""
    finger_time: float = 0.4
    """Time to close or open the fingers, s."""
    max_speed: float = 0.20
    """End-effector speed limit along a path, m/s (the Jaco-2's Cartesian speed)."""
    acceleration: float = 2.0
    """Joint acceleration limit, rad/s²."""
    jerk: float = 10.0
    """Joint jerk limit, rad/s³."""
    settle_tolerance: float = 0.001
    """The arm has settled when the end-effector is this close to its target, m."""
    settle_timeout: float = 1.0
    """Longest wait for settling after a reference ends, s."""
    reach_tolerance: float = 0.005
    """A call reports ``reached`` when the final error is at most this, m."""
    grasp_radius: float = 0.02
    """The weld engages only when the object's axis is this close to the grip point, m."""
    object_radius: float = 0.018
    """Radius of the cylinder standing for a tree, m."""
    object_height: float = 0.07
    """Height of that cylinder, m."""
    object_mass: float = 0.05
    """Mass of that cylinder, kg."""
    image_width: int = 480
    """Default width of rendered frames, px."""
    image_height: int = 360
    """Default height of rendered frames, px."""
    shadows: bool = False
    """Render shadows and multisampling (about 10× slower with software OpenGL)."""
    ik: IkConfig = field(default_factory=IkConfig)
    """Inverse-kinematics solver settings."""

    def __post_init__(self) -> None:
        ratio = self.control_period / self.timestep
        if self.timestep <= 0 or ratio < 1 or abs(ratio - round(ratio)) > 1e-9:
            raise ConfigError(
                f"JacoConfig: control_period = {self.control_period} must be a positive "
                f"whole multiple of timestep = {self.timestep}"
            )
        if not 0.15 <= self.finger_open < self.finger_closed <= 1.35:
            raise ConfigError(
                f"JacoConfig: need 0.15 <= finger_open ({self.finger_open}) < finger_closed "
                f"({self.finger_closed}) <= 1.35, the finger joints' range"
            )
        for name in ("max_speed", "acceleration", "jerk", "reach_tolerance", "object_height"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"JacoConfig: {name} = {getattr(self, name)} must be positive")

    @property
    def substeps(self) -> int:
        return round(self.control_period / self.timestep)

    def limits(self) -> JointLimits:
        return JointLimits.jaco(acceleration=self.acceleration, jerk=self.jerk)
