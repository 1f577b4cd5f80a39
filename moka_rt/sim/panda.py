"""A Franka Panda with a parallel-jaw gripper, built with ``mujoco.MjSpec`` from published facts.

Kinematics follow Franka's modified Denavit-Hartenberg parameters (joint i's body sits at
``RotX(alpha_i) TransX(a_i) TransZ(d_i)`` in link i-1 and turns about its own z). Link masses,
centres of mass and the diagonal of the inertia tensors are the identified values of Gaz et al.
(2019) that Peter Corke's Robotics Toolbox Panda model uses, rounded; off-diagonal inertia terms
are dropped, so the dynamics are approximate (the arm is position-controlled with gravity
compensation, so they matter little). Geoms are primitives (capsules, cylinders, boxes).

The arm never collides with itself (robot geoms have ``contype`` 2, ``conaffinity`` 1) but does
with the table and objects. Each joint has a position actuator ``<joint>_pos`` (stiffness) and a
velocity actuator ``<joint>_vel`` (damping with velocity feed-forward); their sum is clamped to
the published torque limit. The gripper's two slide fingers are coupled by an equality and driven
by one position actuator ``panda_gripper`` whose control is the opening width in metres.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

DH_A = (0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088)
DH_D = (0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0)
DH_ALPHA = (0.0, -math.pi / 2, math.pi / 2, math.pi / 2, -math.pi / 2, math.pi / 2, math.pi / 2)
FLANGE_Z = 0.107
"""Flange offset along joint 7's z axis (m)."""
HAND_YAW = -math.pi / 4
"""The hand is mounted on the flange turned by -45 degrees about its z axis."""
TCP_Z = 0.1034
"""Fingertip centre beyond the flange (m), along the flange's z axis."""

JOINT_NAMES = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINT_NAMES = ("panda_finger_joint1", "panda_finger_joint2")
JOINT_LIMITS = np.array(
    [
        [-2.8973, 2.8973],
        [-1.7628, 1.7628],
        [-2.8973, 2.8973],
        [-3.0718, -0.0698],
        [-2.8973, 2.8973],
        [-0.0175, 3.7525],
        [-2.8973, 2.8973],
    ]
)
VELOCITY_LIMITS = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
"""Joint speed limits (rad/s)."""
ACCELERATION_LIMITS = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
"""Joint acceleration limits (rad/s^2)."""
TORQUE_LIMITS = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
"""Joint torque limits (N m)."""

READY_Q = np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4])
NEUTRAL_Q = np.array([0.0, -1.45, 0.0, -2.75, 0.0, 2.9, math.pi / 4])
"""Arm raised and folded back over its base: out of the top camera's view of the table."""

MAX_GRIPPER_WIDTH = 0.08
"""Full opening of the two fingers together (m); each finger travels 0.04."""
GRIPPER_FORCE = 30.0
"""Largest squeeze force of the gripper's actuator (N)."""

EE_SITE = "ee"
WRIST_CAMERA = "wrist"
BASE_BODY = "panda_link0"
HAND_BODY = "panda_hand"
PAD_FRICTION = (1.5, 0.02, 0.0005)
PAD_SOLREF = (0.005, 1.0)
"""Stiffer than the default contact: the pads sink into a squeezed object by about a millimetre."""
PAD_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)

_LINK_INERTIALS = (
    # mass (kg), centre of mass (m, link frame), inertia diagonal (kg m^2)
    (4.970684, (0.003875, 0.002081, -0.04762), (0.70337, 0.70661, 0.009117)),
    (0.646926, (-0.003141, -0.02872, 0.003495), (0.007962, 0.02811, 0.025995)),
    (3.228604, (0.027518, 0.039252, -0.066502), (0.037242, 0.036155, 0.01083)),
    (3.587895, (-0.05317, 0.104419, 0.027454), (0.025853, 0.019552, 0.028323)),
    (1.225946, (-0.011953, 0.041065, -0.038437), (0.035549, 0.029474, 0.008627)),
    (1.666555, (0.060149, -0.014117, -0.010517), (0.001964, 0.004354, 0.005433)),
    (0.735522, (0.010517, -0.004252, 0.061597), (0.012516, 0.010027, 0.004815)),
)
_KP = (4500.0, 4500.0, 4500.0, 4500.0, 2000.0, 2000.0, 2000.0)
_KV = (150.0, 150.0, 150.0, 150.0, 30.0, 30.0, 30.0)
_LINK_RADIUS = 0.055
_ROBOT_CONTYPE = 2
_ROBOT_CONAFFINITY = 1
_WHITE = (0.92, 0.92, 0.92, 1.0)
_DARK = (0.25, 0.25, 0.27, 1.0)


def rot_x_quat(angle: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by ``angle`` about x."""
    return np.array([math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0])


def rot_z_quat(angle: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by ``angle`` about z."""
    return np.array([math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)])


def joint_offset(index: int) -> np.ndarray:
    """Position of joint ``index`` (0-based) in the previous link's frame (modified DH)."""
    a, d, alpha = DH_A[index], DH_D[index], DH_ALPHA[index]
    return np.array([a, -d * math.sin(alpha), d * math.cos(alpha)])


def configure_robot_geom(geom: mujoco.MjsGeom) -> None:
    """Make ``geom`` a robot geom: it collides with the scene, never with the robot itself."""
    geom.contype = _ROBOT_CONTYPE
    geom.conaffinity = _ROBOT_CONAFFINITY


def configure_pad(geom: mujoco.MjsGeom) -> None:
    """Make ``geom`` a finger pad: high friction that wins over the object's, stiff contact."""
    configure_robot_geom(geom)
    geom.condim = 4
    geom.friction = PAD_FRICTION
    geom.priority = 1
    geom.solref = PAD_SOLREF
    geom.solimp = PAD_SOLIMP


def configure_arm_joint(joint: mujoco.MjsJoint, index: int) -> None:
    """Armature, damping and the torque limit of arm joint ``index`` (0-based)."""
    joint.armature = 0.1
    joint.damping = [1.0, 0.0, 0.0]
    joint.actfrclimited = True
    joint.actfrcrange = [-TORQUE_LIMITS[index], TORQUE_LIMITS[index]]


def configure_finger_joint(joint: mujoco.MjsJoint) -> None:
    """Armature and damping of a finger's slide joint."""
    joint.armature = 0.05
    joint.damping = [2.0, 0.0, 0.0]


def _robot_geom(body: mujoco.MjsBody, **attributes: object) -> mujoco.MjsGeom:
    geom = body.add_geom(**attributes)
    configure_robot_geom(geom)
    return geom


def _add_link_geoms(body: mujoco.MjsBody, index: int) -> None:
    """Joint housing (a cylinder on the joint axis) and a capsule to the next joint."""
    housing = _robot_geom(
        body, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.06, 0.055, 0], rgba=_WHITE
    )
    housing.name = f"panda_link{index + 1}_housing"
    end = joint_offset(index + 1) if index < 6 else np.array([0.0, 0.0, FLANGE_Z - 0.02])
    start = np.array([0.0, 0.0, -0.2]) if index == 0 else np.zeros(3)
    if np.linalg.norm(end - start) > 1e-3:
        segment = _robot_geom(
            body,
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[_LINK_RADIUS, 0, 0],
            fromto=[*start, *end],
            rgba=_WHITE,
        )
        segment.name = f"panda_link{index + 1}_segment"


def _add_hand(flange: mujoco.MjsBody, spec: mujoco.MjSpec, gripper: bool) -> None:
    hand = flange.add_body(name=HAND_BODY, pos=[0, 0, FLANGE_Z], quat=rot_z_quat(HAND_YAW))
    hand.gravcomp = 1.0
    hand.mass = 0.73
    hand.ipos = [0, 0, 0.03]
    hand.inertia = [0.001, 0.0025, 0.0017]
    hand.explicitinertial = True
    _robot_geom(
        hand,
        name="panda_hand_box",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.025, 0.1, 0.026],
        pos=[0, 0, 0.03],
        rgba=_WHITE,
    )
    add_hand_frames(hand)
    if gripper:
        _add_fingers(hand)
        add_gripper_drive(spec)


def add_hand_frames(hand: mujoco.MjsBody) -> None:
    """The fingertip-centre site ``ee`` and the ``wrist`` camera, in the hand's frame."""
    hand.add_site(name=EE_SITE, pos=[0, 0, TCP_Z], size=[0.005, 0, 0], rgba=[1, 0, 0, 0.5])
    # Looks along the fingers (MuJoCo cameras look down their -z): turned by pi about x.
    hand.add_camera(name=WRIST_CAMERA, pos=[0.06, 0, 0.02], quat=rot_x_quat(math.pi), fovy=70.0)


def _add_fingers(hand: mujoco.MjsBody) -> None:
    for side, (joint_name, sign) in enumerate(zip(FINGER_JOINT_NAMES, (1.0, -1.0), strict=True)):
        finger = hand.add_body(name=("panda_leftfinger", "panda_rightfinger")[side])
        finger.pos = [0, 0, 0.0584]
        finger.gravcomp = 1.0
        finger.mass = 0.05
        finger.ipos = [0, sign * 0.012, 0.03]
        finger.inertia = [2e-5, 2e-5, 1e-5]
        finger.explicitinertial = True
        joint = finger.add_joint(
            name=joint_name,
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[0, sign, 0],
            range=[0, MAX_GRIPPER_WIDTH / 2],
        )
        configure_finger_joint(joint)
        _robot_geom(
            finger,
            name=f"{finger.name}_body",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.01, 0.007, 0.027],
            pos=[0, sign * 0.015, 0.027],
            rgba=_DARK,
        )
        pad = finger.add_geom(
            name=f"{finger.name}_pad",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.009, 0.004, 0.009],
            pos=[0, sign * 0.004, TCP_Z - 0.0584],
            rgba=_DARK,
        )
        configure_pad(pad)


def add_gripper_drive(spec: mujoco.MjSpec) -> None:
    """Couple the finger joints and drive their sum (the opening width) with ``panda_gripper``."""
    coupling = spec.add_equality(
        type=mujoco.mjtEq.mjEQ_JOINT, name1=FINGER_JOINT_NAMES[1], name2=FINGER_JOINT_NAMES[0]
    )
    coupling.data[:5] = [0, 1, 0, 0, 0]
    width = spec.add_tendon(name="panda_gripper_width")
    for name in FINGER_JOINT_NAMES:
        width.wrap_joint(name, 1.0)
    actuator = spec.add_actuator(
        name="panda_gripper",
        target="panda_gripper_width",
        trntype=mujoco.mjtTrn.mjTRN_TENDON,
    )
    actuator.set_to_position(kp=1500.0, kv=20.0)
    actuator.ctrlrange = [0, MAX_GRIPPER_WIDTH]
    actuator.ctrllimited = True
    actuator.forcerange = [-GRIPPER_FORCE, GRIPPER_FORCE]
    actuator.forcelimited = True


def add_panda(
    spec: mujoco.MjSpec,
    base_pos: tuple[float, float, float] = (0.0, 0.0, 0.0),
    *,
    gripper: bool = True,
    actuators: bool = True,
) -> mujoco.MjsBody:
    """Add the Panda (base body ``panda_link0``) to ``spec.worldbody`` at ``base_pos``.

    ``gripper=False`` leaves out the fingers (the kinematic model for IK needs only the hand and
    its ``ee`` site); ``actuators=False`` leaves out the joint actuators.
    """
    # Hinge ranges are read in degrees when the spec's compiler says so (MjSpec's default).
    angle_unit = 180.0 / math.pi if spec.compiler.degree else 1.0
    base = spec.worldbody.add_body(name=BASE_BODY, pos=list(base_pos))
    _robot_geom(
        base,
        name="panda_link0_base",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        fromto=[0, 0, 0.0, 0, 0, 0.12],
        size=[0.075, 0, 0],
        rgba=_WHITE,
    )
    parent = base
    for index in range(7):
        mass, com, inertia = _LINK_INERTIALS[index]
        link = parent.add_body(
            name=f"panda_link{index + 1}",
            pos=joint_offset(index),
            quat=rot_x_quat(DH_ALPHA[index]),
        )
        link.mass, link.ipos, link.inertia = mass, list(com), list(inertia)
        link.explicitinertial = True
        link.gravcomp = 1.0
        joint = link.add_joint(
            name=JOINT_NAMES[index],
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=[0, 0, 1],
            range=list(JOINT_LIMITS[index] * angle_unit),
        )
        configure_arm_joint(joint, index)
        _add_link_geoms(link, index)
        parent = link
    if actuators:
        add_arm_actuators(spec)
    _add_hand(parent, spec, gripper)
    return base


def add_arm_actuators(spec: mujoco.MjSpec) -> None:
    """Per arm joint a position actuator ``<joint>_pos`` and a velocity one ``<joint>_vel``."""
    for index, name in enumerate(JOINT_NAMES):
        stiffness = spec.add_actuator(
            name=f"{name}_pos", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT
        )
        stiffness.set_to_position(kp=_KP[index])
        stiffness.ctrlrange = list(JOINT_LIMITS[index])
        stiffness.ctrllimited = True
        damping = spec.add_actuator(
            name=f"{name}_vel", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT
        )
        damping.set_to_velocity(kv=_KV[index])


def dh_forward_kinematics(q: np.ndarray) -> np.ndarray:
    """World-from-fingertip 4x4 pose for joint angles ``q``, base at the origin, in numpy.

    The reference the MuJoCo model is tested against: modified DH, then the flange, the hand's
    -45 degree turn and the fingertip offset.
    """

    def transform(a: float, d: float, alpha: float, theta: float) -> np.ndarray:
        ca, sa, ct, st = math.cos(alpha), math.sin(alpha), math.cos(theta), math.sin(theta)
        return np.array(
            [
                [ct, -st, 0, a],
                [st * ca, ct * ca, -sa, -d * sa],
                [st * sa, ct * sa, ca, d * ca],
                [0, 0, 0, 1],
            ]
        )

    pose = np.eye(4)
    for index in range(7):
        pose = pose @ transform(DH_A[index], DH_D[index], DH_ALPHA[index], float(q[index]))
    pose = pose @ transform(0.0, FLANGE_Z, 0.0, HAND_YAW)
    return pose @ transform(0.0, TCP_Z, 0.0, 0.0)
