"""The eight task scenes: they build, name their parts, judge success from state, and their
scripted solutions solve them in the simulated world."""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np
import pytest

import moka_rt.sim  # noqa: F401  (selects the headless GL backend before mujoco loads)
from moka_rt.sim.tasks import TASKS, UnknownTaskNameError, get_task
from moka_rt.sim.tasks.base import TARGET_ANGLES, GroundTruthAffordance, TableFrame, Task
from moka_rt.sim.world import SimWorld

TABLE = TableFrame(top_z=0.4, x_min=0.3, x_max=0.75, y_min=-0.3, y_max=0.3)
SEEDS = range(5)
SCRIPTED_SEEDS = (0, 3)

PARTS = {
    "table_wiping": (
        "glasses/frame",
        "glasses_case/inside",
        "broom/handle",
        "broom/head",
        "trash_zone",
    ),
    "watch_cleaning": ("watch/face", "cleaner/inside", "cleaner/button"),
    "gift_preparation": ("filler/core", "perfume/bottle", "gift_box/inside"),
    "laptop_packing": ("plug/head", "laptop/port", "laptop/lid_edge"),
    "fur_removing": ("lint_roller/handle", "lint_roller/roller", "sweater/patch"),
    "drawer_closing": ("drawer/handle",),
    "scissor_handing": ("scissors/blades", "scissors/handles", "person_hand_zone"),
    "flower_arrangement": ("roses/stem", "roses/stem_end", "vase/opening"),
}


def stand_in(task: Task, seed: int) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The task on a bare table, plus a free 'probe' box that stands in for a finger."""
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10
    spec.worldbody.add_geom(
        name="table_top",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.45, 0.5, 0.02],
        pos=[0.5, 0, TABLE.top_z - 0.02],
    )
    probe = spec.worldbody.add_body(name="probe", pos=[0, 0.8, 0.5])
    probe.add_freejoint(name="probe/free")
    probe.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.01, 0.01, 0.01], mass=0.05)
    task.build(spec, TABLE, np.random.default_rng(seed))
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def move_free(
    model: mujoco.MjModel, data: mujoco.MjData, body: str, pos: np.ndarray, yaw: float | None = None
) -> None:
    """Teleport the free body ``body`` to ``pos`` (and heading ``yaw``), at rest."""
    joint = model.joint(f"{body}/free")
    adr, dof = joint.qposadr[0], joint.dofadr[0]
    data.qpos[adr : adr + 3] = pos
    if yaw is not None:
        data.qpos[adr + 3 : adr + 7] = [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]
    data.qvel[dof : dof + 6] = 0.0
    mujoco.mj_forward(model, data)


def shift_free(model: mujoco.MjModel, data: mujoco.MjData, body: str, delta: np.ndarray) -> None:
    move_free(model, data, body, data.body(body).xpos + delta)


def set_joint(model: mujoco.MjModel, data: mujoco.MjData, joint: str, q: float) -> None:
    data.qpos[model.joint(joint).qposadr[0]] = q
    mujoco.mj_forward(model, data)


def put_at_site(model, data, body, site, lift=0.001, local_offset=(0.0, 0.0)):
    s = data.site(site)
    offset = s.xmat.reshape(3, 3)[:, :2] @ np.asarray(local_offset)
    move_free(model, data, body, s.xpos + offset + [0, 0, lift])


def hold_with_probe(model, data, body, at: np.ndarray, height=0.06) -> None:
    """Lift ``body`` by ``height`` and put the probe (a stand-in finger) against it at ``at``."""
    shift_free(model, data, body, np.array([0, 0, height]))
    move_free(model, data, "probe", np.asarray(at) + np.array([0, 0, height]))
    mujoco.mj_forward(model, data)
    mujoco.mj_collision(model, data)


# State setters: (index, success?) -> mutation of a freshly built stand-in scene.
def _table_wiping(m, d, task, index, success):
    if index == 0:
        offset = (0.0, 0.0) if success else (0.0, 0.09)
        put_at_site(m, d, "glasses", "glasses_case/inside", local_offset=offset)
        return
    zone = d.site("trash_zone")
    for i, name in enumerate(task.object_groups["trash"]):
        across = 0.0 if success else m.site("trash_zone").size[1] + 0.02
        local = np.array([0.03 * (i - 1), across])
        move_free(
            m,
            d,
            name,
            zone.xpos + zone.xmat.reshape(3, 3)[:, :2] @ local - [0, 0, zone.xpos[2] - TABLE.top_z],
        )


def _watch_cleaning(m, d, task, index, success):
    if index == 0:
        put_at_site(m, d, "watch", "cleaner/inside", local_offset=(0, 0) if success else (0, 0.2))
        return
    set_joint(m, d, "cleaner/button_slide", 0.006 if success else 0.003)
    task.on_step(m, d)


def _gift_preparation(m, d, task, index, success):
    name = ("filler", "perfume")[index]
    put_at_site(m, d, name, "gift_box/inside", local_offset=(0, 0) if success else (0.13, 0))


def _laptop_packing(m, d, task, index, success):
    if index == 0:
        outward = -d.body("laptop").xmat.reshape(3, 3)[:, 1]
        shift_free(m, d, "plug", (0.07 if success else 0.015) * outward)
        return
    set_joint(m, d, "laptop/hinge", np.deg2rad(5.0 if success else 20.0))


def _fur_removing(m, d, task, index, success):
    if index == 0:
        at = d.site("lint_roller/handle").xpos - [0, 0, 0.011 + 0.0095]
        if success:
            hold_with_probe(m, d, "lint_roller", at)
        else:
            shift_free(m, d, "lint_roller", np.array([0, 0, 0.06]))
            mujoco.mj_collision(m, d)
        return
    patch = d.site("sweater/patch")
    for i, name in enumerate(task.object_groups["fur"]):
        across = m.site("sweater/patch").size[1] + (0.03 if success else -0.02)
        local = np.array([0.03 * (i - 1), -across])
        xy = patch.xpos[:2] + patch.xmat.reshape(3, 3)[:2, :2] @ local
        move_free(m, d, name, np.array([*xy, d.body(name).xpos[2]]))


def _drawer_closing(m, d, task, index, success):
    set_joint(m, d, "drawer/slide", 0.005 if success else 0.02)


def _scissor_handing(m, d, task, index, success):
    if index == 0:
        part = "scissors/blades" if success else "scissors/handles"
        hold_with_probe(m, d, "scissors", d.site(part).xpos - [0, 0, 0.0155])
        return
    zone = d.site("person_hand_zone").xpos
    away = np.array([*task.layout.centre, zone[2]]) - zone
    heading = float(np.arctan2(away[1], away[0])) + (0.0 if success else np.pi)
    handles = m.site("scissors/handles").pos
    c, s = np.cos(heading), np.sin(heading)
    move_free(m, d, "scissors", zone - [c * handles[0], s * handles[0], handles[2]], heading)


def _flower_arrangement(m, d, task, index, success):
    opening = d.site("vase/opening").xpos
    move_free(m, d, "roses", opening - [0, 0, 0.05 if success else -0.005], 0.0)


SETTERS: dict[str, Callable] = {
    "table_wiping": _table_wiping,
    "watch_cleaning": _watch_cleaning,
    "gift_preparation": _gift_preparation,
    "laptop_packing": _laptop_packing,
    "fur_removing": _fur_removing,
    "drawer_closing": _drawer_closing,
    "scissor_handing": _scissor_handing,
    "flower_arrangement": _flower_arrangement,
}


def test_registry_lists_the_eight_tasks_and_names_them_in_errors() -> None:
    assert list(TASKS) == list(PARTS)
    assert get_task("drawer_closing") is TASKS["drawer_closing"]
    with pytest.raises(UnknownTaskNameError, match="table_wiping"):
        get_task("dishwashing")


@pytest.mark.parametrize("name", list(TASKS))
def test_task_declares_plan_and_aliases(name: str) -> None:
    cls = TASKS[name]
    assert cls.name == name and cls.instruction
    assert 1 <= len(cls.subtasks) <= 2
    for subtask in cls.subtasks:
        for obj in (subtask.object_grasped, subtask.object_unattached):
            assert obj == "" or obj in cls.aliases


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("name", list(TASKS))
def test_scene_builds_with_named_objects_and_false_predicates(name: str, seed: int) -> None:
    task = TASKS[name]()
    model, data = stand_in(task, seed)
    for obj in task.objects:
        body = model.body(obj)
        assert body.parentid[0] == 0, f"{obj} must be a direct child of the world body"
    for part in PARTS[name]:
        model.site(part)
    for bodies in task.object_groups.values():
        for body in bodies:
            model.body(body)
    for _ in range(150):
        mujoco.mj_step(model, data)
        task.on_step(model, data)
    for index in range(len(task.subtasks)):
        assert not task.check(model, data, index), f"{name} subtask {index} true at reset"
        truth = task.ground_truth(model, data, index)
        assert isinstance(truth, GroundTruthAffordance)
        assert truth.target_angle in TARGET_ANGLES
        # A target, or (pulling a held object from where it is) a post-contact waypoint.
        goal = truth.target if truth.target is not None else truth.post_contact
        assert goal is not None and np.all(np.isfinite(goal))
        assert task.scripted_solution(model, data, index)
    xy = np.array([data.body(o).xpos[:2] for o in task.objects if data.body(o).xpos[2] < 1])
    assert np.all(xy[:, 0] > TABLE.x_min - 0.06) and np.all(xy[:, 0] < TABLE.x_max + 0.06)


@pytest.mark.parametrize("seed", (0, 2))
@pytest.mark.parametrize("name", list(TASKS))
def test_predicates_follow_the_state(name: str, seed: int) -> None:
    for index in range(len(TASKS[name].subtasks)):
        for success in (True, False):
            task = TASKS[name]()
            model, data = stand_in(task, seed)
            SETTERS[name](model, data, task, index, success)
            assert task.check(model, data, index) is success, (name, index, success)


def test_button_press_is_latched_once_reached() -> None:
    task = TASKS["watch_cleaning"]()
    model, data = stand_in(task, 0)
    set_joint(model, data, "cleaner/button_slide", 0.008)
    task.on_step(model, data)
    set_joint(model, data, "cleaner/button_slide", 0.0)
    assert task.check(model, data, 1)
    task.reset(model, data)
    assert not task.check(model, data, 1)


@pytest.mark.parametrize("seed", SCRIPTED_SEEDS)
@pytest.mark.parametrize("name", list(TASKS))
def test_scripted_solution_solves_each_subtask_in_order(name: str, seed: int) -> None:
    world = SimWorld(name, seed)
    for index in range(len(world.task.subtasks)):
        world.run_scripted(world.scripted_solution(index))
        world.step(0.5)
        assert world.check(index), f"{name} seed {seed}: subtask {index} not solved"
        world.go_neutral()


@pytest.mark.parametrize("name", list(TASKS))
def test_doing_nothing_solves_nothing(name: str) -> None:
    world = SimWorld(name, 0)
    world.step(1.5)
    assert not any(world.check(i) for i in range(len(world.task.subtasks)))
