"""Inverse kinematics by damped least squares on MuJoCo's site Jacobian (Block VIII).

:class:`ArmKinematics` solves for the joint angles that put a site (the end-effector point)
at a target position with a target orientation. Each iteration takes the Jacobian of the
site from ``mj_jacSite`` and the step ``Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e`` (Levenberg–Marquardt
damping ``λ`` keeps it finite near singularities), clamped to a maximum norm and to the
limited joints' ranges. A solve starts from several seeds — the current pose, poses turned
toward the target's azimuth, then random poses of a fixed generator — and keeps, among the
solutions that converged and whose every link stays above the floor by a clearance, the one
nearest the current pose. Continuous joints are wrapped to the turn nearest the current
pose, so the arm never unwinds a full revolution to reach an equivalent angle.

It works on a private ``MjData``: solving never disturbs the simulation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared_autonomy.errors import ConfigError
from shared_autonomy.robot._optional import require

Vector = NDArray[np.float64]


@dataclass(frozen=True)
class IkConfig:
    """Settings of the damped-least-squares solver."""

    damping: float = 0.02
    """Levenberg–Marquardt damping ``λ`` of the step (m and rad)."""
    max_iterations: int = 150
    """Iterations per seed before giving up."""
    position_tolerance: float = 1e-4
    """Converged when the site is this close to the target, m."""
    rotation_tolerance: float = 2e-3
    """…and its orientation this close to the target's, rad."""
    rotation_weight: float = 0.2
    """Metres of position error one radian of orientation error counts as."""
    max_step: float = 0.25
    """Largest joint step of one iteration (norm), rad."""
    floor_clearance: float = 0.03
    """Every link but the base stays at least this high above the floor, m."""
    random_seeds: int = 6
    """Random seeds tried after the structured ones."""
    seed: int = 0
    """Seed of the random-seed generator (fixed: the same target gives the same answer)."""


@dataclass(frozen=True, eq=False)
class IkSolution:
    """The outcome of one solve."""

    q: Vector
    """Joint angles, wrapped near the reference pose."""
    position_error: float
    """Distance of the site from the target, m."""
    rotation_error: float
    """Angle between the site's and the target's orientations, rad."""
    clear: bool
    """Every checked link is above the floor clearance."""
    converged: bool
    """Both errors are within tolerance."""

    @property
    def valid(self) -> bool:
        return self.converged and self.clear


class ArmKinematics:
    """Forward and inverse kinematics of a serial arm inside a compiled MuJoCo model.

    Args:
        model: the compiled ``mujoco.MjModel``.
        site: name of the end-effector site.
        joints: names of the arm's hinge joints, base to tip.
        clearance_bodies: names of the bodies kept above the floor (``z = 0``).
        settings: solver settings.
    """

    def __init__(
        self,
        model: Any,
        site: str,
        joints: Sequence[str],
        clearance_bodies: Sequence[str],
        settings: IkConfig | None = None,
    ) -> None:
        self._mj = require("mujoco")
        self.model = model
        self.settings = settings or IkConfig()
        self.data = self._mj.MjData(model)
        self.site = int(model.site(site).id)
        ids = [model.joint(name) for name in joints]
        self.joint_ids = np.array([int(j.id) for j in ids])
        self.qpos = np.array([int(j.qposadr[0]) for j in ids])
        self.dofs = np.array([int(j.dofadr[0]) for j in ids])
        self.limited = np.array([bool(j.limited[0]) for j in ids])
        self.ranges = np.array([j.range.copy() for j in ids], dtype=np.float64)
        self.bodies = np.array([int(model.body(name).id) for name in clearance_bodies])
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        self._rng = np.random.default_rng(self.settings.seed)

    @property
    def n(self) -> int:
        return len(self.qpos)

    def forward(self, q: Vector) -> tuple[Vector, NDArray[np.float64]]:
        """Position and rotation matrix of the site at joint angles ``q``."""
        self.data.qpos[self.qpos] = q
        self._mj.mj_kinematics(self.model, self.data)
        return (
            np.array(self.data.site_xpos[self.site], dtype=np.float64),
            np.array(self.data.site_xmat[self.site], dtype=np.float64).reshape(3, 3),
        )

    def clear_of_floor(self, q: Vector) -> bool:
        """True when every checked body is above the floor clearance at ``q``."""
        self.forward(q)
        heights = np.asarray(self.data.xpos[self.bodies, 2], dtype=np.float64)
        return bool((heights >= self.settings.floor_clearance).all())

    def wrap(self, q: Vector, reference: Vector) -> Vector:
        """``q`` with every continuous joint moved by whole turns to be nearest ``reference``."""
        turns = np.round((reference - q) / (2 * math.pi))
        return np.where(self.limited, q, q + 2 * math.pi * turns)

    def _errors(self, position: Vector, rotation: NDArray[np.float64]) -> tuple[Vector, Vector]:
        mj = self._mj
        current = np.empty(4)
        mj.mju_mat2Quat(current, np.ascontiguousarray(self.data.site_xmat[self.site]))
        target = np.empty(4)
        mj.mju_mat2Quat(target, np.ascontiguousarray(rotation.reshape(9)))
        inverse = np.empty(4)
        mj.mju_negQuat(inverse, current)
        difference = np.empty(4)
        mj.mju_mulQuat(difference, target, inverse)
        turn = np.empty(3)
        mj.mju_quat2Vel(turn, difference, 1.0)
        return position - np.asarray(self.data.site_xpos[self.site], dtype=np.float64), turn

    def refine(self, position: Vector, rotation: NDArray[np.float64], seed: Vector) -> IkSolution:
        """Damped-least-squares iterations from one seed."""
        mj, s = self._mj, self.settings
        q = seed.astype(np.float64).copy()
        weight = np.array([1.0] * 3 + [s.rotation_weight] * 3)
        damping = s.damping**2 * np.eye(6)
        for _ in range(s.max_iterations):
            self.forward(q)
            e_pos, e_rot = self._errors(position, rotation)
            if (
                np.linalg.norm(e_pos) <= s.position_tolerance
                and np.linalg.norm(e_rot) <= s.rotation_tolerance
            ):
                break
            mj.mj_comPos(self.model, self.data)
            mj.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self.site)
            jacobian = np.vstack([self._jacp[:, self.dofs], self._jacr[:, self.dofs]])
            jacobian *= weight[:, None]
            error = np.concatenate([e_pos, e_rot]) * weight
            step = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + damping, error)
            norm = float(np.linalg.norm(step))
            if norm > s.max_step:
                step *= s.max_step / norm
            q = q + step
            q = np.where(self.limited, np.clip(q, self.ranges[:, 0], self.ranges[:, 1]), q)
        self.forward(q)
        e_pos, e_rot = self._errors(position, rotation)
        p_err, r_err = float(np.linalg.norm(e_pos)), float(np.linalg.norm(e_rot))
        return IkSolution(
            q=q,
            position_error=p_err,
            rotation_error=r_err,
            clear=self.clear_of_floor(q),
            converged=p_err <= s.position_tolerance * 2 and r_err <= s.rotation_tolerance * 2,
        )

    def seeds(self, position: Vector, current: Vector) -> list[Vector]:
        """Seeds tried after the current pose: turned toward the target, then random."""
        azimuth = math.atan2(float(position[1]), float(position[0]))
        turned = []
        base = current.copy()
        # Joint 1 of the Jaco turns about −z (its body is flipped), so aim it with the sign of
        # its axis at the current pose rather than assuming one.
        self.forward(current)
        sign = -1.0 if float(self.data.xaxis[self.joint_ids[0], 2]) < 0 else 1.0
        here = math.atan2(
            float(self.data.site_xpos[self.site, 1]), float(self.data.site_xpos[self.site, 0])
        )
        base[0] = current[0] + sign * _angle_difference(azimuth, here)
        turned.append(base)
        low = np.where(self.limited, self.ranges[:, 0], -math.pi)
        high = np.where(self.limited, self.ranges[:, 1], math.pi)
        randoms = [self._rng.uniform(low, high) for _ in range(self.settings.random_seeds)]
        for q in randoms:
            q[0] = base[0]
        return turned + randoms

    def solve(
        self,
        position: Vector,
        rotation: NDArray[np.float64],
        current: Vector,
        extra_seeds: Sequence[Vector] = (),
        local_only: bool = False,
    ) -> IkSolution:
        """Joint angles putting the site at ``position`` with orientation ``rotation``.

        Args:
            position: target point, m.
            rotation: target rotation matrix (columns are the site's axes).
            current: the arm's current joint angles (first seed, and the reference the
                answer is wrapped to and chosen nearest to).
            extra_seeds: further seeds tried right after ``current``.
            local_only: try only ``current`` and ``extra_seeds`` (a waypoint of a path, where
                continuity matters); the structured and random seeds are still tried if none
                of those gives a valid solution.

        Returns:
            The valid solution nearest ``current``, or the best invalid one (check
            :attr:`IkSolution.valid`).
        """
        if position.shape != (3,) or rotation.shape != (3, 3):
            raise ConfigError(
                f"IK target has shapes {position.shape} and {rotation.shape}; "
                "give a point (3,) and a rotation matrix (3, 3)"
            )
        tried: list[IkSolution] = []
        valid: list[IkSolution] = []
        for stage in range(2):
            group = [current, *extra_seeds] if stage == 0 else self.seeds(position, current)
            for seed in group:
                solution = self.refine(position, rotation, seed)
                tried.append(
                    IkSolution(
                        q=self.wrap(solution.q, current),
                        position_error=solution.position_error,
                        rotation_error=solution.rotation_error,
                        clear=solution.clear,
                        converged=solution.converged,
                    )
                )
            valid = [t for t in tried if t.valid]
            if valid and local_only:
                break
        if valid:
            return min(valid, key=lambda t: float(np.abs(t.q - current).sum()))
        return min(tried, key=lambda t: (not t.clear, t.position_error + t.rotation_error))


def _angle_difference(a: float, b: float) -> float:
    return (a - b + math.pi) % (2 * math.pi) - math.pi
