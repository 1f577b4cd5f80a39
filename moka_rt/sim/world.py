"""The simulated world: a task scene, the Panda under end-effector control, cameras, truth.

:class:`SimWorld` is pure (no transport): the ``sim`` actor wraps it. Time only advances in
:meth:`SimWorld.step`. Commands go through :meth:`set_pose_command`, :meth:`set_twist_command`
or :meth:`set_joint_command`; an :class:`~moka_rt.sim.control.ArmController` turns them into
joint targets at ``ik_hz`` and holds the arm when the newest command is older than
``watchdog_s``. Camera conventions are in :mod:`moka_rt.sim.cameras`. The robot is the
built-in primitive Panda, or with ``robot="menagerie"`` the MuJoCo Menagerie's meshed one from a
local checkout (:mod:`moka_rt.sim.menagerie`).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from moka_rt.sim import gl, menagerie, panda, scene
from moka_rt.sim.cameras import CameraImage, CameraRenderer
from moka_rt.sim.control import ArmController, Command, WorkspaceBox
from moka_rt.sim.errors import UnknownTaskError
from moka_rt.sim.ik import DifferentialIK
from moka_rt.sim.objects import ObjectIndex, ObjectPose, WorldTruth
from moka_rt.sim.tasks.base import EEWaypoint, GroundTruthAffordance, Task

DEFAULT_WORKSPACE = WorkspaceBox(
    low=(-0.1, -0.55, scene.TABLE_TOP_Z + 0.012), high=(0.9, 0.55, scene.TABLE_TOP_Z + 0.9)
)
"""Fingertip targets are clipped to this box: over the table, above its top, below the camera."""


@dataclass(frozen=True)
class SimRobotState:
    """Proprioception at one instant (world frame, metres, radians)."""

    time: float
    q: np.ndarray
    dq: np.ndarray
    ee_pos: np.ndarray
    """Fingertip centre (the ``ee`` site)."""
    ee_quat: np.ndarray
    """Gripper orientation (w, x, y, z)."""
    gripper_width: float
    holding: bool
    """True while the watchdog holds the arm (no command, or the newest one is stale)."""


def resolve_task(task: str | Task | None) -> Task | None:
    """A task instance from a registry name, an instance, or ``None`` (the empty table)."""
    if task is None or isinstance(task, Task):
        return task
    from moka_rt.sim.tasks import TASKS

    if task not in TASKS:
        raise UnknownTaskError(f"task {task!r} not found; tasks: {sorted(TASKS)}")
    return TASKS[task]()


class SimWorld:
    """A table scene with the Panda, stepped by the caller; see the module docstring."""

    def __init__(
        self,
        task: str | Task | None = None,
        seed: int = 0,
        *,
        ik_hz: float = 100.0,
        watchdog_s: float = 0.5,
        pose_blend_s: float = 0.2,
        workspace: WorkspaceBox = DEFAULT_WORKSPACE,
        render_size: tuple[int, int] = (640, 480),
        settle_s: float = 0.3,
        robot: str = "builtin",
        menagerie_path: str | None = None,
    ) -> None:
        self._add_robot = menagerie.robot_adder(robot, menagerie_path)
        self.robot = robot
        self.render_size = render_size
        self.settle_s = settle_s
        ik = DifferentialIK(scene.ROBOT_BASE)
        self.controller = ArmController(
            ik, workspace, watchdog_s=watchdog_s, pose_blend_s=pose_blend_s
        )
        self._ik_hz = ik_hz
        self._gl = None
        self._renderer: CameraRenderer | None = None
        self.task: Task | None = None
        self.seed = seed
        self.model: mujoco.MjModel
        self.data: mujoco.MjData
        self._build(resolve_task(task), seed)

    # -- building and resetting ------------------------------------------------------------

    def _build(self, task: Task | None, seed: int) -> None:
        built = scene.build_scene(
            task, np.random.default_rng(seed), self.render_size, self._add_robot
        )
        self.task, self.seed, self.table = task, seed, built.table
        self.model = built.spec.compile()
        self.data = mujoco.MjData(self.model)
        objects = (task.objects if task and task.objects else None) or built.objects
        self.objects = ObjectIndex(
            self.model,
            objects,
            task.aliases if task else {},
            task.object_groups if task else {},
        )
        self._on_step = None
        if task is not None and type(task).on_step is not Task.on_step:
            self._on_step = task.on_step
        self._arm_qpos = np.array([self.model.joint(n).qposadr[0] for n in panda.JOINT_NAMES])
        self._arm_dof = np.array([self.model.joint(n).dofadr[0] for n in panda.JOINT_NAMES])
        self._finger_qpos = np.array(
            [self.model.joint(n).qposadr[0] for n in panda.FINGER_JOINT_NAMES]
        )
        self._pos_act = np.array([self.model.actuator(f"{n}_pos").id for n in panda.JOINT_NAMES])
        self._vel_act = np.array([self.model.actuator(f"{n}_vel").id for n in panda.JOINT_NAMES])
        self._gripper_act = self.model.actuator("panda_gripper").id
        self._ee_site = self.model.site(panda.EE_SITE).id
        self._ik_every = max(1, round(1.0 / (self._ik_hz * self.model.opt.timestep)))
        self._steps = 0
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._set_arm(panda.NEUTRAL_Q, panda.MAX_GRIPPER_WIDTH)
        self._settle()

    def reset(self, task: str | Task | None = None, seed: int | None = None) -> None:
        """Start over, with another task or seed if given (else the same ones); arm at neutral."""
        new_task = resolve_task(task) if task is not None else self.task
        new_seed = self.seed if seed is None else seed
        if new_task is self.task and new_seed == self.seed:
            mujoco.mj_resetData(self.model, self.data)
            self._steps = 0
            self._set_arm(panda.NEUTRAL_Q, panda.MAX_GRIPPER_WIDTH)
            if self.task is not None:
                self.task.reset(self.model, self.data)
            self._settle()
        else:
            self._build(new_task, new_seed)

    def _settle(self) -> None:
        """Let the objects come to rest with the arm held, then restart the clock at 0."""
        self.step(self.settle_s)
        self.data.time = 0.0
        self._steps = 0

    def _set_arm(self, q: np.ndarray, gripper_width: float) -> None:
        self.data.qpos[self._arm_qpos] = q
        self.data.qvel[self._arm_dof] = 0.0
        self.data.qpos[self._finger_qpos] = gripper_width / 2
        self.controller.reset(q, gripper_width)
        self._apply_controls()
        mujoco.mj_forward(self.model, self.data)

    def set_neutral(self, gripper_width: float = panda.MAX_GRIPPER_WIDTH) -> None:
        """Put the arm at the neutral pose at once (no motion), forgetting commands."""
        self._set_arm(panda.NEUTRAL_Q, gripper_width)

    # -- time and commands -----------------------------------------------------------------

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def timestep(self) -> float:
        return float(self.model.opt.timestep)

    @property
    def ik_period_s(self) -> float:
        """Time between two IK ticks: ``1 / ik_hz`` rounded to whole physics steps."""
        return self._ik_every * self.timestep

    def step(self, duration_s: float) -> None:
        """Advance physics by ``duration_s`` (rounded to whole timesteps), ticking the IK."""
        remaining = round(duration_s / self.model.opt.timestep)
        while remaining > 0:
            phase = self._steps % self._ik_every
            if phase == 0:
                self.controller.tick(self.time, self._ik_every * self.model.opt.timestep)
                self._apply_controls()
            if self._on_step is None:
                # Up to the next IK tick in one call: the same steps without a Python loop.
                count = min(remaining, self._ik_every - phase)
                mujoco.mj_step(self.model, self.data, count)
            else:
                count = 1
                mujoco.mj_step(self.model, self.data)
                self._on_step(self.model, self.data)
            self._steps += count
            remaining -= count

    def _apply_controls(self) -> None:
        self.data.ctrl[self._pos_act] = self.controller.q_target
        self.data.ctrl[self._vel_act] = self.controller.dq_target
        self.data.ctrl[self._gripper_act] = self.controller.gripper_width

    def set_pose_command(
        self, pos: np.ndarray, quat_wxyz: np.ndarray, gripper_width: float, stamp_s: float
    ) -> None:
        """Go to this fingertip pose (world frame); latest command wins."""
        command = Command(
            mode="pose",
            stamp_s=stamp_s,
            gripper_width=gripper_width,
            position=np.asarray(pos, dtype=float),
            quaternion=np.asarray(quat_wxyz, dtype=float),
        )
        self.controller.submit(command, self.time)

    def set_twist_command(
        self, linear: np.ndarray, angular: np.ndarray, gripper_width: float, stamp_s: float
    ) -> None:
        """Move the fingertip with this world-frame twist (m/s, rad/s); latest command wins."""
        command = Command(
            mode="twist",
            stamp_s=stamp_s,
            gripper_width=gripper_width,
            linear=np.asarray(linear, dtype=float),
            angular=np.asarray(angular, dtype=float),
        )
        self.controller.submit(command, self.time)

    def set_joint_command(self, q: np.ndarray, gripper_width: float, stamp_s: float) -> None:
        """Move the joints to ``q`` at half the joint speed limits; latest command wins."""
        q = np.clip(np.asarray(q, dtype=float), panda.JOINT_LIMITS[:, 0], panda.JOINT_LIMITS[:, 1])
        command = Command(mode="joint", stamp_s=stamp_s, gripper_width=gripper_width, joints=q)
        self.controller.submit(command, self.time)

    def go_neutral(self, gripper_width: float | None = None, timeout_s: float = 8.0) -> bool:
        """Drive (not teleport) the arm to the neutral pose; True once it is there."""
        width = self.controller.gripper_width if gripper_width is None else gripper_width
        deadline = self.time + timeout_s
        while self.time < deadline:
            self.set_joint_command(panda.NEUTRAL_Q, width, self.time)
            self.step(0.1)
            state = self.robot_state()
            if np.abs(state.q - panda.NEUTRAL_Q).max() < 0.01 and np.abs(state.dq).max() < 0.05:
                return True
        return False

    # -- observation -------------------------------------------------------------------------

    def robot_state(self) -> SimRobotState:
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, self.data.site_xmat[self._ee_site])
        fingers = self.data.qpos[self._finger_qpos]
        return SimRobotState(
            time=self.time,
            q=self.data.qpos[self._arm_qpos].copy(),
            dq=self.data.qvel[self._arm_dof].copy(),
            ee_pos=self.data.site_xpos[self._ee_site].copy(),
            ee_quat=quat,
            gripper_width=float(fingers.sum()),
            holding=self.controller.is_stale(self.time),
        )

    def _camera_renderer(self) -> CameraRenderer:
        if self._gl is None:
            self._gl = gl.new_context(*self.render_size)
        if self._renderer is None:
            self._renderer = CameraRenderer(self.model, self._gl)
        return self._renderer

    def render(
        self, camera: str = "top", width: int | None = None, height: int | None = None
    ) -> CameraImage:
        """RGB-D frame of ``camera`` (default size: ``render_size``)."""
        width, height = width or self.render_size[0], height or self.render_size[1]
        image, _ = self._camera_renderer().render(self.data, camera, width, height)
        return image

    def render_with_segmentation(
        self, camera: str = "top", width: int | None = None, height: int | None = None
    ) -> tuple[CameraImage, np.ndarray]:
        """RGB-D frame plus the geom id of every pixel (int32, -1 where no geom is seen)."""
        width, height = width or self.render_size[0], height or self.render_size[1]
        image, geoms = self._camera_renderer().render(
            self.data, camera, width, height, segmentation=True
        )
        assert geoms is not None
        return image, geoms

    def segment(
        self, camera: str, names: list[str], width: int | None = None, height: int | None = None
    ) -> dict[str, np.ndarray]:
        """Boolean mask per requested name (aliases, child bodies, groups allowed).

        Raises :class:`UnknownObjectError` (listing the visible objects) for a name that is
        unknown or not visible.
        """
        _, geoms = self.render_with_segmentation(camera, width, height)
        return self.objects.masks(geoms, names)

    def visible_objects(self, camera: str = "top") -> tuple[str, ...]:
        """Names of the task's objects (and groups) that cover at least one pixel."""
        _, geoms = self.render_with_segmentation(camera)
        return self.objects.visible(geoms)

    def truth(self) -> WorldTruth:
        """Poses of the task's objects and positions of their named parts, now."""
        objects = {
            name: ObjectPose(pos=self.data.xpos[body].copy(), quat=self.data.xquat[body].copy())
            for name, body in self.objects.bodies.items()
        }
        parts = {
            self.model.site(i).name: self.data.site_xpos[i].copy()
            for i in range(self.model.nsite)
            if "/" in self.model.site(i).name
        }
        return WorldTruth(time=self.time, objects=objects, parts=parts)

    # -- the task --------------------------------------------------------------------------

    def _require_task(self) -> Task:
        if self.task is None:
            raise UnknownTaskError("this world has no task (empty table): nothing to check")
        return self.task

    def check(self, index: int) -> bool:
        """Whether subtask ``index`` has succeeded in the current state."""
        return self._require_task().check(self.model, self.data, index)

    def ground_truth(self, index: int) -> GroundTruthAffordance:
        return self._require_task().ground_truth(self.model, self.data, index)

    def scripted_solution(self, index: int) -> list[EEWaypoint]:
        return self._require_task().scripted_solution(self.model, self.data, index)

    def run_scripted(self, waypoints: list[EEWaypoint], **options: float) -> bool:
        """Drive ``waypoints`` through the pose-command interface at 5 Hz; see
        :func:`moka_rt.sim.scripted.run_waypoints` for the options. True if every waypoint
        was reached within tolerance."""
        from moka_rt.sim.scripted import run_waypoints

        return run_waypoints(self, waypoints, **options)

    def close(self) -> None:
        """Free the render and GL contexts."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None
