"""Differential inverse kinematics of the Panda: end-effector pose targets -> joint targets.

One :class:`DifferentialIK` step solves mink's QP (a frame task on the ``ee`` site, a light
posture task towards the ready pose, joint position limits) on a kinematic copy of the arm (no
fingers, no scene) and then shapes the resulting joint step: the whole step is scaled down so
that no joint exceeds its speed limit or moves faster than it could still stop at the solution
(``sqrt(2 a d)``), and each joint's change of speed is bounded by its acceleration limit. The
direction of motion is kept by the scaling; only the acceleration bound acts per joint.
"""

from __future__ import annotations

import mink
import mujoco
import numpy as np

from moka_rt.sim import panda


def build_arm_model(base_pos: tuple[float, float, float]) -> mujoco.MjModel:
    """The arm alone (hand and ``ee`` site, no fingers, no actuators), base at ``base_pos``."""
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    panda.add_panda(spec, base_pos, gripper=False, actuators=False)
    return spec.compile()


class DifferentialIK:
    """Turns a fingertip pose target into the next joint target, one control step at a time."""

    def __init__(
        self,
        base_pos: tuple[float, float, float],
        *,
        position_cost: float = 1.0,
        orientation_cost: float = 0.5,
        posture_cost: float = 1e-2,
        velocity_scale: float = 1.0,
        acceleration_scale: float = 2.0,
        damping: float = 1e-3,
    ) -> None:
        if not 0.0 < velocity_scale <= 1.0:
            raise ValueError(f"velocity_scale must be in (0, 1], got {velocity_scale}")
        if acceleration_scale <= 0.0:
            raise ValueError(f"acceleration_scale must be positive, got {acceleration_scale}")
        self.model = build_arm_model(base_pos)
        self.configuration = mink.Configuration(self.model)
        self.velocity_limits = panda.VELOCITY_LIMITS * velocity_scale
        self.acceleration_limits = panda.ACCELERATION_LIMITS * acceleration_scale
        self._frame = mink.FrameTask(
            frame_name=panda.EE_SITE,
            frame_type="site",
            position_cost=position_cost,
            orientation_cost=orientation_cost,
            lm_damping=1.0,
        )
        self._posture = mink.PostureTask(self.model, cost=posture_cost)
        self._posture.set_target(panda.READY_Q)
        self._limits = [mink.ConfigurationLimit(self.model)]
        self._damping = damping

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fingertip position and orientation (w, x, y, z) at joint angles ``q``."""
        self.configuration.update(np.asarray(q, dtype=float))
        pose = self.configuration.get_transform_frame_to_world(panda.EE_SITE, "site")
        return pose.translation(), pose.rotation().wxyz

    def step(
        self,
        q: np.ndarray,
        dq: np.ndarray,
        position: np.ndarray,
        quaternion: np.ndarray,
        dt: float,
    ) -> np.ndarray:
        """Joint angles one step of ``dt`` seconds from ``q`` (moving at ``dq``) towards the
        fingertip pose target."""
        q = np.asarray(q, dtype=float)
        self.configuration.update(q)
        target = mink.SE3.from_rotation_and_translation(
            mink.SO3(np.asarray(quaternion, dtype=float)), np.asarray(position, dtype=float)
        )
        self._frame.set_target(target)
        velocity = mink.solve_ik(
            self.configuration,
            [self._frame, self._posture],
            dt,
            solver="daqp",
            damping=self._damping,
            limits=self._limits,
        )
        return q + self.shape_velocity(velocity, dq, dt) * dt

    def shape_velocity(self, velocity: np.ndarray, dq: np.ndarray, dt: float) -> np.ndarray:
        """``velocity`` (a full step to the solution in ``dt``) within the speed, stopping and
        acceleration limits, starting from the current joint speed ``dq``."""
        distance = np.abs(velocity) * dt
        cap = np.minimum(self.velocity_limits, np.sqrt(2 * self.acceleration_limits * distance))
        speed = np.abs(velocity)
        moving = speed > 1e-12
        scale = min(1.0, float(np.min(cap[moving] / speed[moving]))) if moving.any() else 1.0
        change = self.acceleration_limits * dt
        shaped = np.clip(velocity * scale, dq - change, dq + change)
        return np.clip(shaped, -self.velocity_limits, self.velocity_limits)
