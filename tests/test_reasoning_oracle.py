"""The oracle backend on synthetic scenes: its replies pass the real parser and validation, it
picks the marks and tiles the ground truth projects to, and injected errors occur at the set
rates."""

from __future__ import annotations

import string

import numpy as np
import pytest

from moka_rt.msgs import Mark, MarkSet, MotionReply, PlannedSubtask, Tile
from moka_rt.reasoning.oracle import OracleBackend, OracleContext, PinholeCamera, tile_at
from moka_rt.reasoning.prompting import (
    check_request,
    motion_request,
    plan_request,
    single_query_request,
)
from moka_rt.reasoning.replies import parse_check, parse_motion, parse_plan, parse_single
from moka_rt.reasoning.vlm.base import VLMConfigError
from moka_rt.reasoning.vlm.config import VLMConfig
from moka_rt.reasoning.vlm.factory import make_backend
from moka_rt.sim.tasks.base import GroundTruthAffordance, Subtask

WIDTH, HEIGHT, ROWS, COLS = 640, 480, 5, 5
TABLE_Z = 0.0


def top_camera(height: float = 1.0) -> PinholeCamera:
    """Above (0.5, 0) looking down; image up = world +x (forward), image left = world +y."""
    rotation = np.column_stack([[0, -1, 0], [-1, 0, 0], [0, 0, -1]]).astype(float)
    extrinsics = np.eye(4)
    extrinsics[:3, :3] = rotation
    extrinsics[:3, 3] = [0.5, 0.0, height]
    intrinsics = np.array([[500.0, 0, WIDTH / 2], [0, 500.0, HEIGHT / 2], [0, 0, 1]])
    return PinholeCamera(intrinsics, extrinsics)


CAMERA = top_camera()


def tiles() -> list[Tile]:
    w, h = WIDTH // COLS, HEIGHT // ROWS
    return [
        Tile(
            name=f"{string.ascii_lowercase[c]}{ROWS - r}",
            x0=c * w,
            y0=r * h,
            x1=(c + 1) * w,
            y1=(r + 1) * h,
        )
        for r in range(ROWS)
        for c in range(COLS)
    ]


BROOM = {f"P{i}": np.array([0.35 + 0.05 * i, 0.20, 0.01]) for i in range(1, 6)}
TRASH = {f"Q{i}": np.array([0.45, -0.05 - 0.04 * i, 0.01]) for i in range(1, 5)}


def marks(objects: dict[str, dict[str, np.ndarray]]) -> MarkSet:
    drawn = []
    for name, points in objects.items():
        for label, point in points.items():
            u, v = CAMERA.project(point)
            drawn.append(Mark(label=label, x=round(u), y=round(v), object=name))
    return MarkSet(
        width=WIDTH, height=HEIGHT, marks=drawn, grid_rows=ROWS, grid_cols=COLS, tiles=tiles()
    )


SWEEP_SCENE = marks({"broom": BROOM, "trash": TRASH})
SWEEP = PlannedSubtask("Sweep the trash to the right.", "broom", "trash", "sweep right")
SWEEP_TRUTH = GroundTruthAffordance(
    grasp=BROOM["P2"] + [0.004, -0.003, 0.0],
    function=BROOM["P5"] + [0.0, 0.006, 0.0],
    target=TRASH["Q2"] + [0.003, 0.0, 0.0],
    pre_contact=np.array([0.45, 0.05, 0.01]),
    post_contact=np.array([0.45, -0.40, 0.15]),
    target_angle="right",
)
PNG = b"\x89PNG fake annotated image"


def expected_tile(point: np.ndarray, z: float) -> str:
    u, v = CAMERA.project(np.array([point[0], point[1], z]))
    column = int(u // (WIDTH / COLS))
    row = ROWS - int(v // (HEIGHT / ROWS))
    return f"{'abcde'[column]}{row}"


def test_camera_convention_forward_is_up_left_is_left() -> None:
    centre = CAMERA.project(np.array([0.5, 0.0, 0.0]))
    forward = CAMERA.project(np.array([0.6, 0.0, 0.0]))
    left = CAMERA.project(np.array([0.5, 0.1, 0.0]))
    assert centre == pytest.approx((WIDTH / 2, HEIGHT / 2))
    assert forward[1] < centre[1] and forward[0] == pytest.approx(centre[0])
    assert left[0] < centre[0] and left[1] == pytest.approx(centre[1])
    assert tile_at(SWEEP_SCENE, 0, HEIGHT - 1) == "a1" and tile_at(SWEEP_SCENE, 639, 0) == "e5"
    assert tile_at(SWEEP_SCENE, -50, 9999) == "a1"


def motion_context(
    truth: GroundTruthAffordance = SWEEP_TRUTH,
    subtask: PlannedSubtask = SWEEP,
    markset: MarkSet = SWEEP_SCENE,
) -> OracleContext:
    return OracleContext.for_motion(subtask, truth, markset, CAMERA, TABLE_Z)


async def ask_motion(oracle: OracleBackend, context: OracleContext, png: bytes = PNG) -> str:
    request = motion_request(context.subtask, png, context.markset)
    request = request.with_context(context)
    reply = await oracle.complete(request)
    assert reply.backend == "oracle" and "oracle" in reply.model
    return reply.text


async def test_motion_reply_picks_the_nearest_marks_and_the_tiles() -> None:
    text = await ask_motion(OracleBackend(), motion_context())
    assert not text.lstrip().startswith(("{", "```")), "a line of reasoning comes first"
    reply = parse_motion(text, SWEEP_SCENE, SWEEP)
    assert reply == MotionReply(
        grasp_keypoint="P2",
        function_keypoint="P5",
        target_keypoint="Q2",
        pre_contact_tile=expected_tile(SWEEP_TRUTH.pre_contact, TRASH["Q2"][2]),
        post_contact_tile=expected_tile(SWEEP_TRUTH.post_contact, TRASH["Q2"][2]),
        pre_contact_height="same",
        post_contact_height="above",
        target_angle="right",
    )
    assert reply.pre_contact_tile != reply.post_contact_tile


async def test_push_with_nothing_grasped() -> None:
    drawer = {f"Q{i}": np.array([0.55, -0.1 + 0.05 * i, 0.08]) for i in range(1, 4)}
    scene = marks({"drawer": drawer})
    subtask = PlannedSubtask("Close the drawer.", "", "drawer", "push forward")
    truth = GroundTruthAffordance(
        grasp=None,
        function=None,
        target=drawer["Q3"],
        pre_contact=np.array([0.45, 0.05, 0.08]),
        post_contact=np.array([0.62, 0.05, 0.08]),
        target_angle="forward",
    )
    text = await ask_motion(OracleBackend(), motion_context(truth, subtask, scene))
    reply = parse_motion(text, scene, subtask)
    assert (reply.grasp_keypoint, reply.function_keypoint, reply.target_keypoint) == ("", "", "Q3")
    assert reply.pre_contact_height == reply.post_contact_height == "same"
    assert int(reply.post_contact_tile[1]) > int(reply.pre_contact_tile[1]), "forward = up"


async def test_a_sweep_along_the_rows_names_two_tiles_in_the_targets_row() -> None:
    """The sweep's start is just across a row boundary from its target and its end: read alone
    its tile is in the row above, and lifting would sweep diagonally. A diagonal sweep keeps
    the tiles it reads."""
    straight = GroundTruthAffordance(
        grasp=SWEEP_TRUTH.grasp,
        function=SWEEP_TRUTH.function,
        target=np.array([0.592, -0.13, 0.01]),
        pre_contact=np.array([0.598, 0.05, 0.01]),
        post_contact=np.array([0.590, -0.40, 0.01]),
        target_angle="right",
    )
    assert expected_tile(straight.pre_contact, 0.01) == "c4"
    assert expected_tile(straight.target, 0.01) == "d3"
    text = await ask_motion(OracleBackend(), motion_context(straight))
    reply = parse_motion(text, SWEEP_SCENE, SWEEP)
    assert (reply.pre_contact_tile, reply.post_contact_tile) == ("c3", "e3")
    diagonal = GroundTruthAffordance(
        grasp=SWEEP_TRUTH.grasp,
        function=SWEEP_TRUTH.function,
        target=np.array([0.592, -0.13, 0.01]),
        pre_contact=np.array([0.70, 0.05, 0.01]),
        post_contact=np.array([0.45, -0.40, 0.01]),
        target_angle="right",
    )
    text = await ask_motion(OracleBackend(), motion_context(diagonal))
    reply = parse_motion(text, SWEEP_SCENE, SWEEP)
    assert (reply.pre_contact_tile, reply.post_contact_tile) == (
        expected_tile(diagonal.pre_contact, 0.01),
        expected_tile(diagonal.post_contact, 0.01),
    )
    assert reply.pre_contact_tile[1] != reply.post_contact_tile[1]


async def test_plan_and_check_replies() -> None:
    subtasks = (
        Subtask("Put the glasses into the case.", "glasses", "glasses case", "place"),
        Subtask("Sweep the trash.", "broom", "trash", "sweep right"),
    )
    oracle = OracleBackend()
    request = plan_request("Move the glasses, then sweep.", PNG)
    request = request.with_context(OracleContext.for_plan(subtasks))
    plan = parse_plan((await oracle.complete(request)).text)
    assert [p.instruction for p in plan] == [s.instruction for s in subtasks]
    assert plan[1].object_unattached == "trash"
    for success in (True, False):
        check = check_request("Sweep the trash.", PNG, PNG + b"after")
        check = check.with_context(OracleContext.for_check(success))
        assert parse_check((await oracle.complete(check)).text).success is success


async def test_single_query_reply() -> None:
    glasses = {f"P{i}": np.array([0.3, 0.1 + 0.02 * i, 0.01]) for i in range(1, 4)}
    case = {f"Q{i}": np.array([0.6, 0.1 + 0.03 * i, 0.02]) for i in range(1, 4)}
    broom = {f"R{i}": p for i, p in enumerate(BROOM.values(), 1)}
    trash = {f"S{i}": p for i, p in enumerate(TRASH.values(), 1)}
    scene = marks({"glasses": glasses, "glasses case": case, "broom": broom, "trash": trash})
    subtasks = (
        Subtask("Put the glasses into the case.", "glasses", "glasses case", "place"),
        Subtask("Sweep the trash.", "broom", "trash", "sweep right"),
    )
    place = GroundTruthAffordance(
        grasp=glasses["P1"],
        function=None,
        target=case["Q2"],
        pre_contact=case["Q2"] + [0, 0, 0.12],
        post_contact=case["Q2"] + [0, 0, 0.12],
        target_angle="downward",
    )
    context = OracleContext.for_single(subtasks, (place, SWEEP_TRUTH), scene, CAMERA, TABLE_Z)
    request = single_query_request("Glasses into the case, then sweep.", PNG, scene)
    request = request.with_context(context)
    steps = parse_single((await OracleBackend().complete(request)).text, scene)
    assert steps[0][1].grasp_keypoint == "P1" and steps[0][1].target_keypoint == "Q2"
    assert steps[0][1].pre_contact_height == "above"
    assert (steps[1][1].grasp_keypoint, steps[1][1].function_keypoint) == ("R2", "R5")


async def test_missing_context_is_a_clear_error() -> None:
    with pytest.raises(VLMConfigError, match="needs an OracleContext"):
        await OracleBackend().complete(plan_request("x", PNG))


async def test_factory_oracle_uses_the_context_provider() -> None:
    async def provider(request: object) -> OracleContext:
        return motion_context()

    backend = make_backend(VLMConfig(backend="oracle", model="gpt-4o"), oracle=provider)
    reply = await backend.complete(motion_request(SWEEP, PNG, SWEEP_SCENE))
    assert reply.backend == "oracle" and reply.model != "gpt-4o"
    assert parse_motion(reply.text, SWEEP_SCENE, SWEEP).grasp_keypoint == "P2"


async def test_same_request_same_answer_and_seeds_differ() -> None:
    noisy = VLMConfig(oracle_wrong_keypoint_rate=0.5, oracle_wrong_tile_rate=0.5)
    a = await ask_motion(OracleBackend(noisy), motion_context())
    b = await ask_motion(OracleBackend(noisy), motion_context())
    assert a == b
    others = {
        await ask_motion(
            OracleBackend(VLMConfig(oracle_wrong_keypoint_rate=0.5, oracle_seed=s)),
            motion_context(),
        )
        for s in range(1, 8)
    }
    assert len(others) > 1


def _tile_distance(a: str, b: str) -> int:
    return max(abs(ord(a[0]) - ord(b[0])), abs(int(a[1:]) - int(b[1:])))


@pytest.mark.parametrize("rate", [0.1, 0.3])
async def test_injected_error_rates_match_the_configured_rates(rate: float) -> None:
    clean = parse_motion(await ask_motion(OracleBackend(), motion_context()), SWEEP_SCENE, SWEEP)
    keypoint_errors = tile_errors = 0
    trials = 300
    for seed in range(trials):
        config = VLMConfig(
            oracle_wrong_keypoint_rate=rate, oracle_wrong_tile_rate=rate, oracle_seed=seed
        )
        text = await ask_motion(OracleBackend(config), motion_context())
        reply = parse_motion(text, SWEEP_SCENE, SWEEP)  # wrong answers are still valid
        for key in ("grasp_keypoint", "function_keypoint", "target_keypoint"):
            if getattr(reply, key) != getattr(clean, key):
                keypoint_errors += 1
                assert getattr(reply, key)[0] == getattr(clean, key)[0], "same object"
        for key in ("pre_contact_tile", "post_contact_tile"):
            if getattr(reply, key) != getattr(clean, key):
                tile_errors += 1
                assert _tile_distance(getattr(reply, key), getattr(clean, key)) >= 2
        assert reply.target_angle == clean.target_angle
    assert keypoint_errors / (3 * trials) == pytest.approx(rate, abs=0.05)
    assert tile_errors / (2 * trials) == pytest.approx(rate, abs=0.06)


@pytest.mark.parametrize("rate", [0.2, 0.5])
async def test_one_error_per_reply_at_the_reply_rate(rate: float) -> None:
    clean = parse_motion(await ask_motion(OracleBackend(), motion_context()), SWEEP_SCENE, SWEEP)
    keys = (
        "grasp_keypoint",
        "function_keypoint",
        "target_keypoint",
        "pre_contact_tile",
        "post_contact_tile",
    )
    wrong_replies = 0
    trials = 300
    for seed in range(trials):
        config = VLMConfig(oracle_error_rate=rate, oracle_seed=seed)
        reply = parse_motion(
            await ask_motion(OracleBackend(config), motion_context()), SWEEP_SCENE, SWEEP
        )
        wrong = [k for k in keys if getattr(reply, k) != getattr(clean, k)]
        assert len(wrong) <= 1, wrong
        wrong_replies += bool(wrong)
        for key in wrong:
            if key.endswith("_tile"):
                assert _tile_distance(getattr(reply, key), getattr(clean, key)) >= 2
            else:
                assert getattr(reply, key)[0] == getattr(clean, key)[0], "same object"
    assert wrong_replies / trials == pytest.approx(rate, abs=0.06)


async def test_injected_order_rate() -> None:
    subtasks = (
        Subtask("Unplug the cable.", "plug", "laptop", "pull out"),
        Subtask("Close the lid.", "", "laptop lid", "push down"),
    )
    swapped = 0
    trials = 300
    for seed in range(trials):
        oracle = OracleBackend(VLMConfig(oracle_wrong_order_rate=0.25, oracle_seed=seed))
        request = plan_request("Unplug the cable, then close the lid.", PNG)
        request = request.with_context(OracleContext.for_plan(subtasks))
        plan = parse_plan((await oracle.complete(request)).text)
        assert sorted(p.instruction for p in plan) == sorted(s.instruction for s in subtasks)
        swapped += plan[0].instruction != subtasks[0].instruction
    assert swapped / trials == pytest.approx(0.25, abs=0.06)


async def test_a_pull_without_a_target_has_no_target_and_tiles_at_the_held_height() -> None:
    """Unplugging: nothing unattached, the pull's tiles are read at the plug's own height."""
    plug = {f"P{i}": np.array([0.5, -0.05 + 0.01 * i, 0.03]) for i in range(1, 4)}
    scene = marks({"plug": plug})
    subtask = PlannedSubtask("Unplug the cable.", "plug", "", "pull it out")
    truth = GroundTruthAffordance(
        grasp=plug["P2"],
        function=plug["P2"],
        target=None,
        pre_contact=plug["P2"],
        post_contact=plug["P2"] + np.array([0.0, -0.2, 0.0]),
        target_angle="right",
    )
    reply = parse_motion(
        await ask_motion(OracleBackend(), motion_context(truth, subtask, scene)), scene, subtask
    )
    assert (reply.grasp_keypoint, reply.target_keypoint) == ("P2", "")
    assert reply.pre_contact_tile == expected_tile(truth.pre_contact, 0.03)
    assert reply.post_contact_tile == expected_tile(truth.post_contact, 0.03)
    assert reply.pre_contact_height == reply.post_contact_height == "same"
