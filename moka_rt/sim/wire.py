"""Conversions between the simulated world's values and wire messages."""

from __future__ import annotations

import numpy as np

from moka_rt import msgs
from moka_rt.sim.cameras import CameraImage
from moka_rt.sim.objects import WorldTruth
from moka_rt.sim.tasks.base import GroundTruthAffordance, Task
from moka_rt.sim.world import SimRobotState


def camera_frame(image: CameraImage, camera: str, stamp_ns: int, seq: int) -> msgs.CameraFrame:
    return msgs.CameraFrame(
        camera=camera,
        stamp_ns=stamp_ns,
        seq=seq,
        rgb=msgs.Array.from_numpy(image.rgb),
        depth=msgs.Array.from_numpy(image.depth.astype(np.float32, copy=False)),
        intrinsics=np.asarray(image.intrinsics, dtype=float).tolist(),
        extrinsics=np.asarray(image.extrinsics, dtype=float).tolist(),
    )


def robot_state(state: SimRobotState, stamp_ns: int, seq: int) -> msgs.RobotState:
    return msgs.RobotState(
        stamp_ns=stamp_ns,
        seq=seq,
        joint_positions=state.q.tolist(),
        joint_velocities=state.dq.tolist(),
        ee_position=state.ee_pos.tolist(),
        ee_quaternion=state.ee_quat.tolist(),
        gripper_width=float(state.gripper_width),
        holding=bool(state.holding),
    )


def object_masks(masks: dict[str, np.ndarray]) -> msgs.SegmentReply:
    """Non-empty bool masks as uint8 0/1 arrays with their boxes (ends exclusive)."""
    out = []
    for name, mask in masks.items():
        rows = np.flatnonzero(mask.any(axis=1))
        cols = np.flatnonzero(mask.any(axis=0))
        box = [int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1]
        pixels = mask.view(np.uint8) if mask.dtype == bool else mask.astype(np.uint8)
        out.append(msgs.ObjectMask(name=name, mask=msgs.Array.from_numpy(pixels), box=box))
    return msgs.SegmentReply(masks=out)


def truth(world_truth: WorldTruth, task: str, seed: int, stamp_ns: int) -> msgs.Truth:
    return msgs.Truth(
        stamp_ns=stamp_ns,
        task=task,
        seed=seed,
        objects=[
            msgs.ObjectState(name=name, position=pose.pos.tolist(), quaternion=pose.quat.tolist())
            for name, pose in world_truth.objects.items()
        ],
        parts={name: pos.tolist() for name, pos in world_truth.parts.items()},
    )


def task_info(task: Task, seed: int) -> msgs.TaskInfo:
    return msgs.TaskInfo(
        task=task.name,
        seed=seed,
        instruction=task.instruction,
        subtasks=[
            msgs.PlannedSubtask(
                instruction=s.instruction,
                object_grasped=s.object_grasped,
                object_unattached=s.object_unattached,
                motion_direction=s.motion_direction,
            )
            for s in task.subtasks
        ],
        objects=list(getattr(task, "objects", ()) or ()),
        aliases={k: list(v) for k, v in task.aliases.items()},
    )


def _points(value: np.ndarray | None) -> list[float]:
    return [] if value is None else np.asarray(value, dtype=float).tolist()


def ground_truth(index: int, gt: GroundTruthAffordance) -> msgs.GroundTruth:
    return msgs.GroundTruth(
        index=index,
        grasp=_points(gt.grasp),
        function=_points(gt.function),
        target=_points(gt.target),
        pre_contact=_points(gt.pre_contact),
        post_contact=_points(gt.post_contact),
        target_angle=gt.target_angle,
        grasp_yaw=None if gt.grasp_yaw is None else float(gt.grasp_yaw),
        release=bool(gt.release),
        parts=dict(gt.parts),
        target_region=[float(v) for v in gt.target_region],
    )


def ground_truth_affordance(message: msgs.GroundTruth) -> GroundTruthAffordance:
    def arr(v: list[float]) -> np.ndarray | None:
        return np.asarray(v, dtype=float) if v else None

    return GroundTruthAffordance(
        grasp=arr(message.grasp),
        function=arr(message.function),
        target=arr(message.target),
        pre_contact=arr(message.pre_contact),
        post_contact=arr(message.post_contact),
        target_angle=message.target_angle,
        grasp_yaw=message.grasp_yaw,
        release=message.release,
        parts=dict(message.parts),
        target_region=tuple(message.target_region),
    )
