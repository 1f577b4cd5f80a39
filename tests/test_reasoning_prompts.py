"""Prompt building: the templates render, the ablation switches change the prompt as intended,
examples go in as image-then-reply turns; the example store; the parse-reply command."""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import pytest

from moka_rt.msgs import Mark, MarkSet, PlannedSubtask
from moka_rt.reasoning.errors import ValidationError
from moka_rt.reasoning.examples import Example, ExampleStore, ExampleStoreError
from moka_rt.reasoning.parse_cli import main as parse_reply
from moka_rt.reasoning.prompting import (
    PROMPTS_DIR,
    PromptError,
    check_request,
    describe_marks,
    motion_request,
    plan_request,
    reask_request,
    render,
    single_query_request,
    template,
)
from moka_rt.reasoning.vlm.base import ImagePart, TextPart, VLMRequest

PNG = b"\x89PNG annotated"
SWEEP = PlannedSubtask("Sweep the trash off the table.", "broom", "trash", "sweep to the right")
MARKS = MarkSet(
    width=500,
    height=500,
    grid_rows=5,
    grid_cols=5,
    tiles=[],
    marks=[Mark(label=f"P{i}", x=i, y=i, object="broom") for i in range(1, 4)]
    + [Mark(label=f"Q{i}", x=i, y=i, object="trash") for i in range(1, 3)],
)
DEFINITION = "the red mark (P) where the gripper should grasp the grasped object"
COT = "Think step by step before you answer"
NO_COT = "Give the JSON only"
FORMAT = '"pre_contact_height": "same"'


def texts(request: VLMRequest, role: str | None = None) -> str:
    return "\n".join(
        p.text
        for m in request.messages
        if role in (None, m.role)
        for p in m.parts
        if isinstance(p, TextPart)
    )


def images(request: VLMRequest) -> list[bytes]:
    return [p.png for m in request.messages for p in m.parts if isinstance(p, ImagePart)]


def test_every_template_renders_without_leftover_placeholders() -> None:
    values = {
        "instruction": "Do it.",
        "subtask_json": "{}",
        "marks": "marks",
        "grid": "a1 to e5",
        "grid_rows": 5,
        "grid_cols": 5,
    }
    names = sorted(str(p.relative_to(PROMPTS_DIR)) for p in PROMPTS_DIR.rglob("*.md"))
    assert "motion/definitions.md" in names and "check.md" in names
    for name in names:
        assert not re.search(r"\{[a-z][a-z0-9_]*\}", template(name, **values)), name


def test_unknown_placeholder_and_missing_template() -> None:
    with pytest.raises(PromptError, match=r"uses \{colour\}, which is not given; given: a"):
        render("The {colour} mark", {"a": 1})
    assert render('{"key": 1} {a}', {"a": 2}) == '{"key": 1} 2'
    with pytest.raises(PromptError, match="cannot be read"):
        template("no_such.md")


def test_plan_request() -> None:
    request = plan_request("Close the drawer.", PNG)
    assert request.purpose == "plan" and images(request) == [PNG]
    assert "Instruction: Close the drawer." in texts(request)
    assert '"object_unattached"' in texts(request)


def test_motion_request_default_has_every_part() -> None:
    request = motion_request(SWEEP, PNG, MARKS)
    system = texts(request, "system")
    assert DEFINITION in system and COT in system and FORMAT in system and NO_COT not in system
    query = texts(request, "user")
    assert '"object_grasped": "broom"' in query
    assert "red marks P1, P2, P3 on the broom (the grasped object)" in query
    assert "blue marks Q1, Q2 on the trash (the unattached object)" in query
    assert "tiles a1 to e5 (columns a-e left to right, rows 1-5 bottom to top)" in query
    assert "forward = away from the robot = toward the top of the image" in system
    assert request.messages[-1].parts[-1] == ImagePart(PNG)


def test_without_point_descriptions_only_the_definitions_go() -> None:
    full = motion_request(SWEEP, PNG, MARKS)
    ablated = motion_request(SWEEP, PNG, MARKS, point_descriptions=False)
    system = texts(ablated, "system")
    assert DEFINITION not in system and FORMAT in system and COT in system
    assert texts(full, "system").replace(template("motion/definitions.md") + "\n\n", "") == system
    assert texts(ablated, "user") == texts(full, "user")


def test_without_chain_of_thought_the_json_is_asked_for_alone() -> None:
    ablated = motion_request(SWEEP, PNG, MARKS, chain_of_thought=False)
    system = texts(ablated, "system")
    assert COT not in system and NO_COT in system and DEFINITION in system


def test_examples_come_as_image_then_reply_before_the_query(tmp_path: Path) -> None:
    examples = [
        Example(b"png-a", SWEEP, "reply A", "table_wiping", 3, 1, MARKS),
        Example(
            b"png-b",
            PlannedSubtask("Close the drawer.", "", "drawer"),
            "reply B",
            "drawer_closing",
            4,
        ),
    ]
    request = motion_request(SWEEP, PNG, MARKS, examples=examples)
    roles = [m.role for m in request.messages]
    assert roles == ["system", "user", "assistant", "user", "assistant", "user"]
    assert images(request) == [b"png-a", b"png-b", PNG]
    assert request.messages[2].parts == (TextPart("reply A"),)
    assert "Close the drawer." in texts(request) and "reply B" in texts(request)


def test_single_query_request_lists_every_object_and_asks_for_a_list() -> None:
    request = single_query_request("Sweep the trash.", PNG, MARKS)
    assert request.purpose == "single"
    assert "marks P1, P2, P3 on the broom; Q1, Q2 on the trash" in texts(request, "user")
    system = texts(request, "system")
    assert "one object per subtask" in system and DEFINITION in system
    assert "List the subtasks the instruction asks for" in system
    ablated = single_query_request(
        "Sweep.", PNG, MARKS, point_descriptions=False, chain_of_thought=False
    )
    assert DEFINITION not in texts(ablated) and NO_COT in texts(ablated)


def test_check_request_has_before_then_after() -> None:
    request = check_request("Close the drawer.", b"before", b"after")
    assert images(request) == [b"before", b"after"]
    parts = request.messages[0].parts
    assert parts[1] == TextPart("Before:") and parts[3] == TextPart("After:")
    assert '"success": true' in texts(request)


def test_reask_appends_the_reply_and_the_error() -> None:
    request = motion_request(SWEEP, PNG, MARKS)
    again = reask_request(request, "bad reply", ValidationError(["target_keypoint is empty."]))
    assert again.messages[:-2] == request.messages
    assert (
        again.messages[-2].role == "assistant" and again.messages[-2].parts[0].text == "bad reply"
    )
    assert "target_keypoint is empty." in again.messages[-1].parts[0].text


def test_describe_marks_without_objects() -> None:
    push = PlannedSubtask("Close the drawer.", "", "drawer")
    drawer = MarkSet(
        width=10,
        height=10,
        grid_rows=5,
        grid_cols=5,
        tiles=[],
        marks=[Mark(label="Q1", x=1, y=1, object="drawer")],
    )
    assert describe_marks(drawer, push) == (
        "no red marks, as no object is grasped and blue marks Q1 on the drawer (the unattached "
        "object)"
    )


def test_example_store_round_trip_and_deterministic_selection(tmp_path: Path) -> None:
    store = ExampleStore(tmp_path / "examples")
    assert store.select(3) == []
    saved = []
    for seed in (5, 2, 9):
        for task, index in (("table_wiping", 1), ("drawer_closing", 0)):
            saved.append(
                Example(
                    f"img{seed}{task}".encode(), SWEEP, f"reply {seed}", task, seed, index, MARKS
                )
            )
    for example in saved:
        store.save(example)
    assert store.save(saved[0]) == store.save(saved[0]), "identical examples are stored once"
    assert len(store.examples()) == 6
    chosen = store.select(2, task="table_wiping", exclude_seed=2)
    assert [e.seed for e in chosen] == [5, 9]
    assert chosen == ExampleStore(tmp_path / "examples").select(
        2, task="table_wiping", exclude_seed=2
    )
    assert chosen[0] in saved and chosen[0].markset == MARKS
    assert [e.task for e in store.select(10, subtask_index=0)] == ["drawer_closing"] * 3
    assert not list((tmp_path / "examples").rglob(".*"))


def test_example_store_names_a_broken_entry(tmp_path: Path) -> None:
    broken = tmp_path / "t" / "seed1-k0-abc"
    broken.mkdir(parents=True)
    (broken / "example.json").write_text("{not json")
    with pytest.raises(ExampleStoreError, match=str(broken)):
        ExampleStore(tmp_path).examples()


def run_cli(argv: list[str], text: str) -> tuple[int, str]:
    out = io.StringIO()
    code = parse_reply(argv, io.StringIO(text), out)
    return code, out.getvalue()


GOOD = (
    'Grasp the handle.\n```json\n{"grasp_keypoint": "p2", "function_keypoint": "P4", '
    '"target_keypoint": "Q1", "pre_contact_tile": "B2", "post_contact_tile": "d2", '
    '"pre_contact_height": "same", "post_contact_height": "above", "target_angle": "up",}\n```'
)


def test_parse_reply_cli_motion() -> None:
    code, out = run_cli(["--stage", "motion"], GOOD)
    assert code == 0
    assert json.loads(out) == {
        "grasp_keypoint": "P2",
        "function_keypoint": "P4",
        "target_keypoint": "Q1",
        "pre_contact_tile": "b2",
        "post_contact_tile": "d2",
        "pre_contact_height": "same",
        "post_contact_height": "above",
        "target_angle": "upward",
    }
    code, out = run_cli(["--stage", "motion", "--points", "P1,P2,Q1", "--grid", "3x3"], GOOD)
    assert code == 1 and out.count("\n") == 1
    assert "'P4' is not a mark drawn on the image" in out and "'d2' is not a tile of the 3x3" in out
    code, out = run_cli(["--stage", "motion", "--grasped", "", "--points", "Q1"], GOOD)
    assert code == 1 and "nothing is grasped" in out


def test_parse_reply_cli_plan_and_errors() -> None:
    plan = (
        "[{'instruction': 'Close the drawer', 'object_grasped': None, "
        "'object_unattached': 'drawer', 'motion_direction': 'push'}]"
    )
    code, out = run_cli(["--stage", "plan"], plan)
    assert code == 0 and json.loads(out)[0]["object_unattached"] == "drawer"
    code, out = run_cli(["--stage", "plan"], "no idea")
    assert code == 1 and out.startswith("plan reply rejected: no JSON")
    code, out = run_cli(["--stage", "check"], '{"success": false}')
    assert code == 0 and json.loads(out)["success"] is False
    with pytest.raises(SystemExit) as info:
        run_cli(["--stage", "motion", "--grid", "five"], GOOD)
    assert info.value.code == 2
