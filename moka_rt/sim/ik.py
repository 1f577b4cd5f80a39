"""Differential inverse kinematics of the Panda: end-effector pose targets -> joint targets.

One :class:`DifferentialIK` step solves mink's QP (a frame task on the ``ee`` site, a light
posture task towards the ready pose, joint position limits) on a kinematic copy of the arm (no
fingers, no scene) and then shapes the resulting joint step: the whole step is scaled down so
that no joint exceeds its speed limit or moves faster than it could still stop at the solution
(``sqrt(2 a d)``), and each joint's change of speed is bounded by its acceleration limit. The
direction of motion is kept by the scaling; only the acceleration bound acts per joint.

The QP is the one ``mink.solve_ik`` builds (same tasks, residuals, damping and
``ConfigurationLimit`` bounds), but it is assembled here and handed to DAQP as a box-constrained
problem: every joint of the arm is a limited hinge, so the limit rows are simple bounds. This
skips qpsolvers' generic problem conversion, the dense limit matrix and the limit check's
logging, which together cost about three quarters of a step; :meth:`DifferentialIK.solve`
returns what ``mink.solve_ik`` would (the tests compare them).
"""

from __future__ import annotations

import daqp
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
        frame = mink.FrameTask(
            frame_name=panda.EE_SITE,
            frame_type="site",
            position_cost=position_cost,
            orientation_cost=orientation_cost,
            lm_damping=1.0,
        )
        posture = mink.PostureTask(self.model, cost=posture_cost)
        posture.set_target(panda.READY_Q)
        self.frame_task = frame
        self.tasks: tuple[mink.FrameTask, mink.PostureTask] = (frame, posture)
        self.limits = (mink.ConfigurationLimit(self.model),)
        """What mink's QP is given; :meth:`solve` uses the same bounds as simple bounds."""
        self.damping = damping
        limit = self.limits[0]
        self._lower = limit.lower[: self.model.nq].copy()
        self._upper = limit.upper[: self.model.nq].copy()
        self._limit_gain = limit.gain
        nv = self.model.nv
        if np.any(self.model.jnt_type != mujoco.mjtJoint.mjJNT_HINGE) or self.model.nq != nv:
            raise ValueError("the IK's QP assumes an arm of hinge joints only")
        self._no_rows = np.zeros((0, nv))
        self._bound_sense = np.zeros(nv, dtype=np.intc)
        self._target = np.empty(7)

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fingertip position and orientation (w, x, y, z) at joint angles ``q``."""
        self.configuration.update(np.asarray(q, dtype=float))
        pose = self.configuration.get_transform_frame_to_world(panda.EE_SITE, "site")
        return pose.translation(), pose.rotation().wxyz

    def set_target(self, position: np.ndarray, quaternion: np.ndarray) -> None:
        """The fingertip pose (world frame, w-x-y-z quaternion) the frame task pulls towards."""
        # FrameTask.set_target copies the pose, so one buffer serves every step.
        self._target[:4] = quaternion
        self._target[4:] = position
        self.frame_task.set_target(mink.SE3(wxyz_xyz=self._target))

    def solve(self, q: np.ndarray, dt: float) -> np.ndarray:
        """Joint velocity of mink's IK QP at ``q`` for a step of ``dt`` towards the target.

        Raises ``mink.NoSolutionFound`` if DAQP reports no solution (as ``mink.solve_ik``).
        """
        q = np.asarray(q, dtype=float)
        self.configuration.update(q)
        frame, posture = self.tasks
        weighted_jacobian, weighted_error, frame_mu = frame.compute_qp_residual(self.configuration)
        # The posture task's Jacobian is the identity (hinges only): its share of W^T W is
        # the diagonal cost^2 and of the linear term cost * weighted error, so it is added
        # without stacking a 7x7 identity under the frame task's rows.
        posture_error = posture.cost * (-posture.gain * (q - posture.target_q))
        posture_mu = posture.lm_damping * float(posture_error @ posture_error)
        hessian = weighted_jacobian.T @ weighted_jacobian
        hessian.flat[:: self.model.nv + 1] += posture.cost**2 + self.damping + frame_mu + posture_mu
        linear = -(weighted_error @ weighted_jacobian) - posture.cost * posture_error
        upper = self._limit_gain * (self._upper - q)
        lower = self._limit_gain * (self._lower - q)
        step, _, exitflag, _ = daqp.solve(
            hessian, linear, self._no_rows, upper, lower, self._bound_sense
        )
        if exitflag <= 0:
            raise mink.NoSolutionFound("daqp")
        return step / dt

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
        self.set_target(position, quaternion)
        velocity = self.solve(q, dt)
        return q + self.shape_velocity(velocity, dq, dt) * dt

    def shape_velocity(self, velocity: np.ndarray, dq: np.ndarray, dt: float) -> np.ndarray:
        """``velocity`` (a full step to the solution in ``dt``) within the speed, stopping and
        acceleration limits, starting from the current joint speed ``dq``."""
        speed = np.abs(velocity)
        # cap / speed per joint, cap = min(speed limit, sqrt(2 a dt speed)); a joint that does
        # not move (speed below 1e-12) gets a ratio above 1e6 and so never limits the scale.
        inverse = 1.0 / np.maximum(speed, 1e-12)
        ratio = np.minimum(
            self.velocity_limits * inverse, np.sqrt(2 * dt * self.acceleration_limits * inverse)
        )
        scale = min(1.0, float(ratio.min()))
        change = self.acceleration_limits * dt
        shaped = np.minimum(np.maximum(velocity * scale, dq - change), dq + change)
        return np.minimum(np.maximum(shaped, -self.velocity_limits), self.velocity_limits)
