"""The contract between a task scene and the simulated world.

A task adds its objects to a MuJoCo spec on the table, names them (object name -> body name at
the root of that object's subtree, parts as sites ``<object>/<part>``), says what the subtasks are,
judges each subtask from simulator state, knows the ground-truth affordance of each subtask (what a
perfect MOKA reply would lift to), and has a scripted privileged solution used to prove that the
scene can be solved.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import ClassVar

import mujoco
import numpy as np

TARGET_ANGLES = ("forward", "backward", "left", "right", "upward", "downward")
"""Allowed ``target_angle`` values; ``forward`` is +x (away from the robot base), ``left`` is +y."""


@dataclass(frozen=True)
class Subtask:
    """One step of a task, as the high-level plan names it, plus its ground-truth parts."""

    instruction: str
    """Free-form wording of the subtask."""
    object_grasped: str
    """Object picked up for the subtask, "" when nothing is grasped (a push, a press)."""
    object_unattached: str
    """Object acted upon without grasping it, "" when none."""
    motion_direction: str
    """Short free-form description of the motion, as the high-level plan would give it."""


@dataclass(frozen=True)
class TableFrame:
    """Where the table is: objects go on its top inside ``[x_min, x_max] x [y_min, y_max]``."""

    top_z: float
    x_min: float
    x_max: float
    y_min: float
    y_max: float


@dataclass(frozen=True)
class GroundTruthAffordance:
    """The affordance of a subtask in world coordinates (metres), as MOKA's reply would lift to it.

    ``grasp`` is the grasp keypoint (on ``object_grasped``), ``function`` the function keypoint
    (the point of the tool that makes contact; the gripper tip when nothing is grasped: then
    ``None``), ``target`` the target keypoint (on ``object_unattached``, or a free point when
    there is none), ``pre_contact`` and ``post_contact`` the waypoints the function point passes
    before and after ``target``. ``release`` says whether the gripper opens at the end.
    """

    grasp: np.ndarray | None
    function: np.ndarray | None
    target: np.ndarray | None
    pre_contact: np.ndarray | None
    post_contact: np.ndarray | None
    target_angle: str
    grasp_yaw: float | None = None
    """Yaw (rad, about world z) of a top-down grasp that holds, for the scripted solution."""
    release: bool = True
    parts: dict[str, str] = field(default_factory=dict)
    """Site names of the ground-truth parts: keys ``grasp``, ``function``, ``target``."""
    target_region: tuple[float, ...] = ()
    """A put-down into a container: ``(x, y, yaw, half_x, half_y)`` of the floor area (world
    metres, radians) where a target is as good as ``target``; () = only near ``target``."""


@dataclass(frozen=True)
class EEWaypoint:
    """One end-effector target of a scripted solution.

    ``pos`` is the fingertip centre in world coordinates, ``yaw`` the gripper's rotation about
    world z with the fingers pointing down, ``gripper`` the commanded opening in metres
    (0 closed, about 0.08 fully open), ``settle_s`` the time to hold this target once reached.
    """

    pos: np.ndarray
    yaw: float
    gripper: float
    settle_s: float = 0.0
    max_speed: float = 0.25
    """Fingertip speed limit (m/s) on the way to this waypoint."""


class Task(ABC):
    """A table-top scene with subtasks and their success predicates."""

    name: ClassVar[str]
    instruction: ClassVar[str]
    subtasks: ClassVar[tuple[Subtask, ...]]
    aliases: ClassVar[dict[str, tuple[str, ...]]]
    """Object name -> other names a VLM might use ("broom": ("brush",))."""
    objects: tuple[str, ...] = ()
    """Root object bodies the scene added (distractors included); filled by :meth:`build`."""
    object_groups: dict[str, tuple[str, ...]] = {}  # noqa: RUF012  (replaced per instance)
    """Name -> bodies segmented as one object ("trash": ("trash_0", "trash_1")); per instance."""

    @abstractmethod
    def build(self, spec: mujoco.MjSpec, table: TableFrame, rng: np.random.Generator) -> None:
        """Add the task's objects, joints, sites and distractors to ``spec.worldbody``."""

    @abstractmethod
    def check(self, model: mujoco.MjModel, data: mujoco.MjData, index: int) -> bool:
        """Whether subtask ``index`` has succeeded in the current state."""

    @abstractmethod
    def ground_truth(
        self, model: mujoco.MjModel, data: mujoco.MjData, index: int
    ) -> GroundTruthAffordance:
        """The affordance a perfect reply would give for subtask ``index`` in this state."""

    @abstractmethod
    def scripted_solution(
        self, model: mujoco.MjModel, data: mujoco.MjData, index: int
    ) -> list[EEWaypoint]:
        """End-effector waypoints from privileged state that solve subtask ``index``."""

    def on_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:  # noqa: B027
        """Called by the world after every physics step: latch events (a button pressed once)."""

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:  # noqa: B027
        """Called by the world when an episode restarts on the built scene: clear latches."""
