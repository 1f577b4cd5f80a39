"""The optional Menagerie Panda: loading a checkout laid out like MuJoCo Menagerie's, the name
mapping, IK through it, a task scene on it, and the errors for a missing or wrong checkout.

The checkout is a fixture written by the test: ``franka_emika_panda/panda.xml`` with Menagerie's
compiler settings, default classes, body tree (poses and inertials), joint, tendon, equality,
actuator and keyframe names, and its collision and visual mesh assets as small box meshes
(binary STL and OBJ files) instead of the real scans.
"""

import struct

import mujoco
import numpy as np
import pytest

from moka_rt.sim import menagerie, panda, scene
from moka_rt.sim.poses import quat_angle, top_down_quat
from moka_rt.sim.world import SimWorld

COLLISION_MESHES = {
    "link0_c": "link0.stl",
    "link1_c": "link1.stl",
    "link2_c": "link2.stl",
    "link3_c": "link3.stl",
    "link4_c": "link4.stl",
    "link5_c0": "link5_collision_0.obj",
    "link5_c1": "link5_collision_1.obj",
    "link5_c2": "link5_collision_2.obj",
    "link6_c": "link6.stl",
    "link7_c": "link7.stl",
    "hand_c": "hand.stl",
}
VISUAL_MESHES = ("link0_0", "link1", "link2", "link3_0", "link4_0", "link5_0", "link6_0")
VISUAL_MESHES += ("link7_0", "hand_0", "finger_0", "finger_1")

# Menagerie's panda.xml, its visual geoms cut to one or two per body; {assets} and {pads} are
# filled in below.
PANDA_XML = """<mujoco model="panda">
  <compiler angle="radian" meshdir="assets" autolimits="true"/>
  <option integrator="implicit"/>
  <default>
    <default class="panda">
      <material specular="0.5" shininess="0.25"/>
      <joint armature="0.1" damping="1" axis="0 0 1" range="-2.8973 2.8973"/>
      <general dyntype="none" biastype="affine" ctrlrange="-2.8973 2.8973" forcerange="-87 87"/>
      <default class="finger">
        <joint axis="0 1 0" type="slide" range="0 0.04"/>
      </default>
      <default class="visual">
        <geom type="mesh" contype="0" conaffinity="0" group="2"/>
      </default>
      <default class="collision">
        <geom type="mesh" group="3"/>
        {pads}
      </default>
    </default>
  </default>
  <asset>
    <material class="panda" name="white" rgba="1 1 1 1"/>
    <material class="panda" name="black" rgba="0.25 0.25 0.25 1"/>
    {assets}
  </asset>
  <worldbody>
    <light name="top" pos="0 0 2" mode="trackcom"/>
    <body name="link0" childclass="panda">
      <inertial mass="0.629769" pos="-0.041018 -0.00014 0.049974"
          fullinertia="0.00315 0.00388 0.004285 8.2904e-7 0.00015 8.2299e-6"/>
      <geom mesh="link0_0" material="white" class="visual"/>
      <geom mesh="link0_c" class="collision"/>
      <body name="link1" pos="0 0 0.333">
        <inertial mass="4.970684" pos="0.003875 0.002081 -0.04762"
            fullinertia="0.70337 0.70661 0.0091170 -0.00013900 0.0067720 0.019169"/>
        <joint name="joint1"/>
        <geom material="white" mesh="link1" class="visual"/>
        <geom mesh="link1_c" class="collision"/>
        <body name="link2" quat="1 -1 0 0">
          <inertial mass="0.646926" pos="-0.003141 -0.02872 0.003495"
              fullinertia="0.0079620 2.8110e-2 2.5995e-2 -3.925e-3 1.0254e-2 7.04e-4"/>
          <joint name="joint2" range="-1.7628 1.7628"/>
          <geom material="white" mesh="link2" class="visual"/>
          <geom mesh="link2_c" class="collision"/>
          <body name="link3" pos="0 -0.316 0" quat="1 1 0 0">
            <joint name="joint3"/>
            <inertial mass="3.228604" pos="2.7518e-2 3.9252e-2 -6.6502e-2"
                fullinertia="3.7242e-2 3.6155e-2 1.083e-2 -4.761e-3 -1.1396e-2 -1.2805e-2"/>
            <geom mesh="link3_0" material="white" class="visual"/>
            <geom mesh="link3_c" class="collision"/>
            <body name="link4" pos="0.0825 0 0" quat="1 1 0 0">
              <inertial mass="3.587895" pos="-5.317e-2 1.04419e-1 2.7454e-2"
                  fullinertia="2.5853e-2 1.9552e-2 2.8323e-2 7.796e-3 -1.332e-3 8.641e-3"/>
              <joint name="joint4" range="-3.0718 -0.0698"/>
              <geom mesh="link4_0" material="white" class="visual"/>
              <geom mesh="link4_c" class="collision"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="1 -1 0 0">
                <inertial mass="1.225946" pos="-1.1953e-2 4.1065e-2 -3.8437e-2"
                    fullinertia="3.5549e-2 2.9474e-2 8.627e-3 -2.117e-3 -4.037e-3 2.29e-4"/>
                <joint name="joint5"/>
                <geom mesh="link5_0" material="black" class="visual"/>
                <geom mesh="link5_c0" class="collision"/>
                <geom mesh="link5_c1" class="collision"/>
                <geom mesh="link5_c2" class="collision"/>
                <body name="link6" quat="1 1 0 0">
                  <inertial mass="1.666555" pos="6.0149e-2 -1.4117e-2 -1.0517e-2"
                      fullinertia="1.964e-3 4.354e-3 5.433e-3 1.09e-4 -1.158e-3 3.41e-4"/>
                  <joint name="joint6" range="-0.0175 3.7525"/>
                  <geom mesh="link6_0" material="white" class="visual"/>
                  <geom mesh="link6_c" class="collision"/>
                  <body name="link7" pos="0.088 0 0" quat="1 1 0 0">
                    <inertial mass="7.35522e-01" pos="1.0517e-2 -4.252e-3 6.1597e-2"
                        fullinertia="1.2516e-2 1.0027e-2 4.815e-3 -4.28e-4 -1.196e-3 -7.41e-4"/>
                    <joint name="joint7"/>
                    <geom mesh="link7_0" material="white" class="visual"/>
                    <geom mesh="link7_c" class="collision"/>
                    <body name="link8" pos="0 0 0.107">
                      <body name="hand" quat="0.9238795 0 0 -0.3826834">
                        <inertial mass="0.73" pos="-0.01 0 0.03"
                            diaginertia="0.001 0.0025 0.0017"/>
                        <geom mesh="hand_0" material="white" class="visual"/>
                        <geom mesh="hand_c" class="collision"/>
                        <body name="left_finger" pos="0 0 0.0584">
                          {finger}
                          <joint name="finger_joint1" class="finger"/>
                        </body>
                        <body name="right_finger" pos="0 0 0.0584" quat="0 0 0 1">
                          {finger}
                          <joint name="finger_joint2" class="finger"/>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <contact>
    <exclude body1="link7" body2="link8"/>
  </contact>
  <tendon>
    <fixed name="split">
      <joint joint="finger_joint1" coef="0.5"/>
      <joint joint="finger_joint2" coef="0.5"/>
    </fixed>
  </tendon>
  <equality>
    <joint joint1="finger_joint1" joint2="finger_joint2" solimp="0.95 0.99 0.001"
        solref="0.005 1"/>
  </equality>
  <actuator>
    <general class="panda" name="actuator1" joint="joint1" gainprm="4500" biasprm="0 -4500 -450"/>
    <general class="panda" name="actuator2" joint="joint2" gainprm="4500" biasprm="0 -4500 -450"
        ctrlrange="-1.7628 1.7628"/>
    <general class="panda" name="actuator3" joint="joint3" gainprm="3500" biasprm="0 -3500 -350"/>
    <general class="panda" name="actuator4" joint="joint4" gainprm="3500" biasprm="0 -3500 -350"
        ctrlrange="-3.0718 -0.0698"/>
    <general class="panda" name="actuator5" joint="joint5" gainprm="2000" biasprm="0 -2000 -200"
        forcerange="-12 12"/>
    <general class="panda" name="actuator6" joint="joint6" gainprm="2000" biasprm="0 -2000 -200"
        forcerange="-12 12" ctrlrange="-0.0175 3.7525"/>
    <general class="panda" name="actuator7" joint="joint7" gainprm="2000" biasprm="0 -2000 -200"
        forcerange="-12 12"/>
    <general class="panda" name="actuator8" tendon="split" forcerange="-100 100"
        ctrlrange="0 255" gainprm="0.01568627451 0 0" biasprm="0 -100 -10"/>
  </actuator>
  <keyframe>
    <key name="home" qpos="0 0 0 -1.57079 0 1.57079 -0.7853 0.04 0.04"
        ctrl="0 0 0 -1.57079 0 1.57079 -0.7853 255"/>
  </keyframe>
</mujoco>
"""
FINGER_XML = """<inertial mass="0.015" pos="0 0 0" diaginertia="2.375e-6 2.375e-6 7.5e-7"/>
<geom mesh="finger_0" material="white" class="visual"/>
<geom mesh="finger_1" material="black" class="visual"/>
<geom mesh="finger_0" class="collision"/>
""" + "\n".join(f'<geom class="fingertip_pad_collision_{i}"/>' for i in range(1, 6))
PADS = [
    ("0.0085 0.004 0.0085", "0 0.0055 0.0445"),
    ("0.003 0.002 0.003", "0.0055 0.002 0.05"),
    ("0.003 0.002 0.003", "-0.0055 0.002 0.05"),
    ("0.003 0.002 0.0035", "0.0055 0.002 0.0395"),
    ("0.003 0.002 0.0035", "-0.0055 0.002 0.0395"),
]


def _write_box_mesh(path, half: float, centre: tuple[float, float, float]) -> None:
    """A cube as a binary STL or a Wavefront OBJ file, by the file's suffix."""
    corners = [
        tuple(c + half * s for c, s in zip(centre, signs, strict=True))
        for signs in [(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]
    ]
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1)]
    faces += [(2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]
    if path.suffix == ".obj":
        lines = [f"v {x} {y} {z}" for x, y, z in corners]
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
        path.write_text("\n".join(lines) + "\n")
        return
    data = bytearray(b"\0" * 80 + struct.pack("<I", len(faces)))
    for face in faces:
        data += struct.pack("<3f", 0, 0, 0)
        for index in face:
            data += struct.pack("<3f", *corners[index])
        data += struct.pack("<H", 0)
    path.write_bytes(bytes(data))


def write_menagerie_panda(root) -> None:
    """A ``franka_emika_panda`` folder under ``root`` laid out like the Menagerie's."""
    folder = root / "franka_emika_panda"
    (folder / "assets").mkdir(parents=True)
    files = dict(COLLISION_MESHES) | {name: f"{name}.obj" for name in VISUAL_MESHES}
    for name, file in files.items():
        # Small boxes around each link's frame; the finger's stays clear of the pads.
        finger = name.startswith("finger")
        centre = (0.0, 0.012, 0.02) if finger else (0.0, 0.0, 0.0)
        _write_box_mesh(folder / "assets" / file, 0.008 if finger else 0.02, centre)
    assets = [f'<mesh name="{name}" file="{file}"/>' for name, file in COLLISION_MESHES.items()]
    assets += [f'<mesh file="{name}.obj"/>' for name in VISUAL_MESHES]
    pads = [
        f'<default class="fingertip_pad_collision_{i}">'
        f'<geom type="box" size="{size}" pos="{pos}"/></default>'
        for i, (size, pos) in enumerate(PADS, start=1)
    ]
    xml = PANDA_XML.format(assets="\n".join(assets), pads="\n".join(pads), finger=FINGER_XML)
    (folder / "panda.xml").write_text(xml)


@pytest.fixture(scope="module")
def checkout(tmp_path_factory):
    root = tmp_path_factory.mktemp("mujoco_menagerie")
    write_menagerie_panda(root)
    return root


def test_fixture_is_a_valid_menagerie_model(checkout):
    model = mujoco.MjModel.from_xml_path(str(checkout / "franka_emika_panda" / "panda.xml"))
    assert model.nu == 8 and model.nmesh > 10
    assert model.actuator("actuator8").trnid[0] == model.tendon("split").id


def test_the_checkout_is_found_from_its_root_folder_file_or_environment(checkout, monkeypatch):
    xml = (checkout / "franka_emika_panda" / "panda.xml").resolve()
    assert menagerie.find_panda_xml(checkout) == xml
    assert menagerie.find_panda_xml(checkout / "franka_emika_panda") == xml
    assert menagerie.find_panda_xml(xml) == xml
    monkeypatch.setenv(menagerie.MENAGERIE_ENV, str(checkout))
    assert menagerie.find_panda_xml(None) == xml


def test_missing_checkout_errors_name_the_path_and_the_setting(tmp_path, monkeypatch):
    with pytest.raises(menagerie.MenagerieNotFoundError, match=str(tmp_path / "nowhere")):
        SimWorld(None, robot="menagerie", menagerie_path=str(tmp_path / "nowhere"))
    monkeypatch.delenv(menagerie.MENAGERIE_ENV, raising=False)
    with pytest.raises(menagerie.MenagerieNotFoundError, match="MOKA_RT_MENAGERIE"):
        SimWorld(None, robot="menagerie")
    with pytest.raises(menagerie.UnknownRobotError, match="builtin"):
        SimWorld(None, robot="ur5")


def test_a_panda_xml_that_is_not_menageries_is_refused(tmp_path):
    folder = tmp_path / "franka_emika_panda"
    folder.mkdir()
    (folder / "panda.xml").write_text(
        '<mujoco><worldbody><body name="link0"/></worldbody></mujoco>'
    )
    with pytest.raises(menagerie.NotAMenageriePandaError, match=r"missing .*'link1'"):
        SimWorld(None, robot="menagerie", menagerie_path=str(tmp_path))


def test_a_checkout_without_its_meshes_is_refused(checkout, tmp_path):
    folder = tmp_path / "franka_emika_panda"
    folder.mkdir()
    (folder / "panda.xml").write_text((checkout / "franka_emika_panda" / "panda.xml").read_text())
    with pytest.raises(menagerie.NotAMenageriePandaError, match=r"link0\.stl"):
        SimWorld(None, robot="menagerie", menagerie_path=str(tmp_path))


def test_menagerie_robot_has_the_builtin_names_meshes_and_kinematics(checkout):
    world = SimWorld(None, robot="menagerie", menagerie_path=str(checkout), settle_s=0.0)
    model = world.model
    hand = model.body(panda.HAND_BODY).id
    assert model.body(panda.BASE_BODY).parentid[0] == 0
    fingers = [model.joint(name).bodyid[0] for name in panda.FINGER_JOINT_NAMES]
    assert [model.body(b).name for b in fingers] == ["panda_leftfinger", "panda_rightfinger"]
    assert model.body(fingers[0]).parentid[0] == hand
    assert model.site(panda.EE_SITE).bodyid[0] == hand
    assert model.cam_bodyid[model.camera(panda.WRIST_CAMERA).id] == hand
    assert model.actuator("panda_gripper").trntype[0] == mujoco.mjtTrn.mjTRN_TENDON
    assert model.nmesh > 10 and model.nu == 15
    assert not any("actuator" in model.actuator(i).name for i in range(model.nu))
    pads = [g for g in range(model.ngeom) if model.geom_priority[g] == 1]
    assert len(pads) == 10 and all(model.geom_condim[g] == 4 for g in pads)
    # Franka's kinematics: the fingertip site where the built-in arm's is, at any joint angles.
    builtin = SimWorld(None, settle_s=0.0)
    for q in np.random.default_rng(0).uniform(*panda.JOINT_LIMITS.T, size=(5, 7)):
        for w in (world, builtin):
            for name, angle in zip(panda.JOINT_NAMES, q, strict=True):
                w.data.qpos[w.model.joint(name).qposadr[0]] = angle
            mujoco.mj_kinematics(w.model, w.data)
        mine, reference = world.robot_state(), builtin.robot_state()
        np.testing.assert_allclose(mine.ee_pos, reference.ee_pos, atol=1e-6)
        assert quat_angle(mine.ee_quat, reference.ee_quat) < 1e-6
    world.close()
    builtin.close()


def test_ik_reaches_a_target_and_the_gripper_closes_on_the_menagerie_robot(checkout):
    world = SimWorld(None, robot="menagerie", menagerie_path=str(checkout), settle_s=0.0)
    target, quat = np.array([0.55, -0.1, scene.TABLE_TOP_Z + 0.15]), top_down_quat(0.4)
    for _ in range(15):
        world.set_pose_command(target, quat, 0.0, world.time)
        world.step(0.2)
    state = world.robot_state()
    assert np.linalg.norm(state.ee_pos - target) < 0.005
    assert np.degrees(quat_angle(state.ee_quat, quat)) < 2.0
    assert state.gripper_width < 0.005
    world.close()


@pytest.mark.parametrize("name", ["drawer_closing", "laptop_packing"])
def test_a_task_scene_is_solved_by_its_scripted_solution_on_the_menagerie_robot(checkout, name):
    world = SimWorld(name, seed=0, robot="menagerie", menagerie_path=str(checkout))
    assert world.render("top").rgb.shape == (480, 640, 3)
    for index in range(len(world.task.subtasks)):
        assert not world.check(index)
        world.run_scripted(world.scripted_solution(index))
        world.step(0.5)
        assert world.check(index), f"{name}: subtask {index} not solved"
        world.go_neutral()
    world.close()
