"""The Panda model: kinematics against the published DH parameters, limits, gripper."""

import math

import mujoco
import numpy as np
import pytest

from moka_rt.sim import panda

PUBLISHED_LIMITS = [
    (-2.8973, 2.8973),
    (-1.7628, 1.7628),
    (-2.8973, 2.8973),
    (-3.0718, -0.0698),
    (-2.8973, 2.8973),
    (-0.0175, 3.7525),
    (-2.8973, 2.8973),
]


def _compiled(degree: bool = False) -> tuple[mujoco.MjModel, mujoco.MjData]:
    spec = mujoco.MjSpec()
    spec.compiler.degree = degree
    panda.add_panda(spec)
    model = spec.compile()
    return model, mujoco.MjData(model)


def _dh_reference(q: np.ndarray) -> np.ndarray:
    """Craig's modified DH written out independently of the module under test."""
    a = [0, 0, 0, 0.0825, -0.0825, 0, 0.088]
    d = [0.333, 0, 0.316, 0, 0.384, 0, 0]
    alpha = [0, -math.pi / 2, math.pi / 2, math.pi / 2, -math.pi / 2, math.pi / 2, math.pi / 2]

    def rot_x(t):
        return np.array(
            [
                [1, 0, 0, 0],
                [0, math.cos(t), -math.sin(t), 0],
                [0, math.sin(t), math.cos(t), 0],
                [0, 0, 0, 1],
            ]
        )

    def rot_z(t):
        return np.array(
            [
                [math.cos(t), -math.sin(t), 0, 0],
                [math.sin(t), math.cos(t), 0, 0],
                [0, 0, 1, 0],
                [0, 0, 0, 1],
            ]
        )

    def trans(x, y, z):
        pose = np.eye(4)
        pose[:3, 3] = [x, y, z]
        return pose

    pose = np.eye(4)
    for i in range(7):
        pose = pose @ rot_x(alpha[i]) @ trans(a[i], 0, 0) @ trans(0, 0, d[i]) @ rot_z(q[i])
    return pose @ trans(0, 0, 0.107) @ rot_z(-math.pi / 4) @ trans(0, 0, 0.1034)


def _ee_pose(model, data, q) -> np.ndarray:
    data.qpos[:7] = q
    mujoco.mj_kinematics(model, data)
    pose = np.eye(4)
    pose[:3, :3] = data.site(panda.EE_SITE).xmat.reshape(3, 3)
    pose[:3, 3] = data.site(panda.EE_SITE).xpos
    return pose


def test_forward_kinematics_at_ready_pose_matches_dh_within_1mm():
    model, data = _compiled()
    pose = _ee_pose(model, data, panda.READY_Q)
    reference = _dh_reference(panda.READY_Q)
    assert np.linalg.norm(pose[:3, 3] - reference[:3, 3]) < 1e-3
    assert np.abs(pose[:3, :3] - reference[:3, :3]).max() < 1e-6
    # The ready pose points the fingers straight down, 0.307 m in front of the base.
    assert pose[2, 2] == pytest.approx(-1.0)
    assert pose[0, 3] == pytest.approx(0.3069, abs=1e-3)


def test_forward_kinematics_matches_dh_over_the_joint_range():
    model, data = _compiled()
    rng = np.random.default_rng(7)
    limits = np.array(PUBLISHED_LIMITS)
    for _ in range(50):
        q = rng.uniform(limits[:, 0], limits[:, 1])
        pose = _ee_pose(model, data, q)
        reference = _dh_reference(q)
        assert np.linalg.norm(pose[:3, 3] - reference[:3, 3]) < 1e-3
        assert np.abs(pose[:3, :3] - reference[:3, :3]).max() < 1e-6
        assert np.allclose(panda.dh_forward_kinematics(q), reference, atol=1e-9)


@pytest.mark.parametrize("degree", [False, True])
def test_joint_limits_are_the_published_ones_in_radians(degree):
    model, _ = _compiled(degree)
    for name, limits in zip(panda.JOINT_NAMES, PUBLISHED_LIMITS, strict=True):
        joint = model.joint(name)
        assert bool(model.jnt_limited[joint.id])
        assert np.allclose(model.jnt_range[joint.id], limits)


def test_torque_and_speed_limits_are_published_values():
    model, _ = _compiled()
    ranges = np.array([model.jnt_actfrcrange[model.joint(n).id] for n in panda.JOINT_NAMES])
    assert np.allclose(ranges[:, 1], [87, 87, 87, 87, 12, 12, 12])
    assert np.allclose(panda.VELOCITY_LIMITS, [2.175] * 4 + [2.61] * 3)


def test_gripper_fingers_open_to_8cm_and_pads_have_friction():
    model, _ = _compiled()
    for name in panda.FINGER_JOINT_NAMES:
        assert np.allclose(model.jnt_range[model.joint(name).id], [0.0, 0.04])
    for name in ("panda_leftfinger_pad", "panda_rightfinger_pad"):
        geom = model.geom(name)
        assert geom.condim[0] in (4, 6)
        assert geom.friction[0] > 1.0
    assert model.actuator("panda_gripper").ctrlrange[1] == pytest.approx(0.08)


def test_link_masses_follow_the_identified_values():
    model, _ = _compiled()
    masses = [model.body(f"panda_link{i}").mass[0] for i in range(1, 8)]
    assert np.allclose(
        masses, [4.970684, 0.646926, 3.228604, 3.587895, 1.225946, 1.666555, 0.735522]
    )


def test_neutral_and_ready_poses_are_within_limits():
    limits = np.array(PUBLISHED_LIMITS)
    for q in (panda.NEUTRAL_Q, panda.READY_Q):
        assert np.all(q > limits[:, 0]) and np.all(q < limits[:, 1])
