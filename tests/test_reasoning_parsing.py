"""Reply parsing and validation: real-looking replies, validation errors, and generated or
mutated replies (the parser returns a result or raises ReplyError, never anything else)."""

from __future__ import annotations

import json
import string
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from moka_rt.msgs import Mark, MarkSet, MotionReply, PlannedSubtask, Tile
from moka_rt.reasoning import relaxed_json
from moka_rt.reasoning.errors import ParseError, ReplyError, ValidationError
from moka_rt.reasoning.replies import (
    canonical_key,
    normalise_angle,
    normalise_height,
    normalise_label,
    normalise_tile,
    parse_check,
    parse_motion,
    parse_plan,
    parse_single,
    reask_message,
)
from moka_rt.reasoning.validation import MOTION_KEYS, TARGET_ANGLES

SWEEP = PlannedSubtask("Sweep the trash off the table.", "broom", "trash", "sweep to the right")
PUSH = PlannedSubtask("Close the drawer.", "", "drawer", "push it forward")
LIFT = PlannedSubtask("Grasp the fur remover.", "fur remover", "", "lift it up")


def grid_tiles(cols: int, rows: int, width: int, height: int) -> list[Tile]:
    w, h = width // cols, height // rows
    return [
        Tile(
            name=f"{string.ascii_lowercase[c]}{rows - r}",
            x0=c * w,
            y0=r * h,
            x1=(c + 1) * w,
            y1=(r + 1) * h,
        )
        for r in range(rows)
        for c in range(cols)
    ]


def scene(grasped: str = "broom", unattached: str = "trash") -> MarkSet:
    marks = [Mark(label=f"P{i}", x=40 * i, y=100, object=grasped) for i in range(1, 6)]
    marks += [Mark(label=f"Q{i}", x=40 * i, y=300, object=unattached) for i in range(1, 5)]
    return MarkSet(
        width=500,
        height=500,
        marks=marks,
        grid_rows=5,
        grid_cols=5,
        tiles=grid_tiles(5, 5, 500, 500),
    )


MARKS = scene()
EXPECTED = MotionReply(
    grasp_keypoint="P2",
    function_keypoint="P4",
    target_keypoint="Q1",
    pre_contact_tile="b2",
    post_contact_tile="d2",
    pre_contact_height="same",
    post_contact_height="above",
    target_angle="right",
)

REAL_REPLIES = {
    "gpt4o_fenced": """The subtask is to sweep the trash with the broom. The broom's handle is
marked by P2, so the robot should grasp there. The head of the broom, P4, makes contact with the
trash at Q1. The motion starts at b2, to the left of the trash, and ends at d2 after which the
broom is lifted.

```json
{
  "grasp_keypoint": "P2",
  "function_keypoint": "P4",
  "target_keypoint": "Q1",
  "pre_contact_tile": "b2",
  "post_contact_tile": "d2",
  "pre_contact_height": "same",
  "post_contact_height": "above",
  "target_angle": "right"
}
```""",
    "bare_after_prose": 'Answer: {"grasp_keypoint": "P2", "function_keypoint": "P4", '
    '"target_keypoint": "Q1", "pre_contact_tile": "b2", "post_contact_tile": "d2", '
    '"pre_contact_height": "same", "post_contact_height": "above", "target_angle": "right"} '
    "Hope this helps!",
    "comments_trailing_commas": """```json
{
  // grasp at the handle
  "grasp_keypoint": "P2",
  "function_keypoint": "P4", # the head
  "target_keypoint": "Q1", /* the trash */
  "pre_contact_tile": "b2",
  "post_contact_tile": "d2",
  "pre_contact_height": "same",
  "post_contact_height": "above",
  "target_angle": "right",
}
```""",
    "python_dict": "Here it is: ```python\n{'grasp_keypoint': 'P2', 'function_keypoint': 'P4', "
    "'target_keypoint': 'Q1', 'pre_contact_tile': 'b2', 'post_contact_tile': 'd2', "
    "'pre_contact_height': 'same', 'post_contact_height': 'above', 'target_angle': 'right', "
    "'done': True, 'note': None}\n```",
    "synonyms_and_case": """```JSON
{"Grasp Keypoint": "p 2", "functionKeypoint": "P-4", "target_point": "q1",
 "Pre-contact tile": "B2", "post_contact_tile": "tile D2", "pre_contact_height": "Same height",
 "post_contact_height": "ABOVE", "target_angle": "Rightward"}
```""",
    "wrapped": '```json\n{"reasoning": "handle then head", "response": {"grasp_keypoint": "P2", '
    '"function_keypoint": "P4", "target_keypoint": "Q1", "pre_contact_tile": "b2", '
    '"post_contact_tile": "d2", "pre_contact_height": "same", "post_contact_height": "above", '
    '"target_angle": "right"}}\n```',
    "list_of_one": '[{"grasp_keypoint": "P2", "function_keypoint": "P4", "target_keypoint": "Q1",'
    ' "pre_contact_tile": "b2", "post_contact_tile": "d2", "pre_contact_height": "same", '
    '"post_contact_height": "above", "target_angle": "right"}]',
    "last_block_wins": """A wrong first attempt:
```json
{"grasp_keypoint": "P1", "function_keypoint": "P5", "target_keypoint": "Q3",
 "pre_contact_tile": "a1", "post_contact_tile": "a2", "pre_contact_height": "same",
 "post_contact_height": "same", "target_angle": "left"}
```
On reflection the handle is P2:
```json
{"grasp_keypoint": "P2", "function_keypoint": "P4", "target_keypoint": "Q1",
 "pre_contact_tile": "b2", "post_contact_tile": "d2", "pre_contact_height": "same",
 "post_contact_height": "above", "target_angle": "right"}
```""",
    "key_value_lines": """- grasp_keypoint: P2
- function_keypoint: P4
- target_keypoint: Q1
- pre_contact_tile: b2
- post_contact_tile: d2
- pre_contact_height: same
- post_contact_height: above
- target_angle: right""",
    "bare_words": "{grasp_keypoint: P2, function_keypoint: P4, target_keypoint: Q1, "
    "pre_contact_tile: b2, post_contact_tile: d2, pre_contact_height: same, "
    "post_contact_height: above, target_angle: right}",
    "typographic_quotes": "{\u201cgrasp_keypoint\u201d: \u201cP2\u201d, \u201cfunction_keypoint"
    "\u201d: \u201cP4\u201d, \u201ctarget_keypoint\u201d: \u201cQ1\u201d, \u201cpre_contact_tile"
    "\u201d: \u201cb2\u201d, \u201cpost_contact_tile\u201d: \u201cd2\u201d, \u201cpre_contact_"
    "height\u201d: \u201csame\u201d, \u201cpost_contact_height\u201d: \u201cabove\u201d, "
    "\u201ctarget_angle\u201d: \u201cright\u201d}",
    "missing_commas_unclosed_fence": """```json
{
  "grasp_keypoint": "P2"
  "function_keypoint": "P4"
  "target_keypoint": "Q1"
  "pre_contact_tile": "b2"
  "post_contact_tile": "d2"
  "pre_contact_height": "same"
  "post_contact_height": "above"
  "target_angle": "right"
}""",
}


@pytest.mark.parametrize("name", sorted(REAL_REPLIES))
def test_real_looking_replies_parse_to_the_same_motion(name: str) -> None:
    assert parse_motion(REAL_REPLIES[name], MARKS, SWEEP) == EXPECTED


def test_push_reply_with_none_and_na_for_unused_keypoints() -> None:
    text = """Nothing is grasped; the gripper pushes the drawer front at Q2 forward.
```json
{"grasp_keypoint": null, "function_keypoint": "n/a", "target_keypoint": "Q2",
 "pre_contact_tile": "c1", "post_contact_tile": "c3", "pre_contact_height": "same",
 "post_contact_height": "same", "target_angle": "Forwards"}
```"""
    reply = parse_motion(text, scene("", "drawer"), PUSH)
    assert reply == MotionReply("", "", "Q2", "c1", "c3", "same", "same", "forward")


def test_lift_reply_may_leave_out_target_and_function() -> None:
    text = (
        '{"grasp_keypoint": "P3", "pre_contact_tile": "", "post_contact_tile": "c4", '
        '"pre_contact_height": "none", "post_contact_height": "above", "target_angle": "up"}'
    )
    reply = parse_motion(text, scene("fur remover", ""), LIFT)
    assert reply == MotionReply("P3", "", "", "", "c4", "same", "above", "upward")


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        ("p1", "P1"),
        ("P 1", "P1"),
        ("P-01", "P1"),
        ("point Q3", "Q3"),
        ("[P2]", "P2"),
        (["P5"], "P5"),
        ("none", ""),
        ("N/A", ""),
        (None, ""),
        ("", ""),
        ("null", ""),
        ("P1 or P2", "P1 or P2"),
    ],
)
def test_normalise_label(value: object, expected: str) -> None:
    assert normalise_label(value) == expected


@pytest.mark.parametrize(
    ("value", "expected"),
    [("A1", "a1"), ("tile c 3", "c3"), ("e5.", "e5"), ("None", ""), ("b02", "b2")],
)
def test_normalise_tile(value: str, expected: str) -> None:
    assert normalise_tile(value) == expected


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        ("up", "upward"),
        ("Down", "downward"),
        ("front", "forward"),
        ("forwards", "forward"),
        ("back", "backward"),
        ("Backwards", "backward"),
        ("to the left", "left"),
        ("rightwards", "right"),
        ("UPWARD", "upward"),
        ("diagonal", "diagonal"),
    ],
)
def test_normalise_angle(value: str, expected: str) -> None:
    assert normalise_angle(value) == expected


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        ("Same", "same"),
        ("same height", "same"),
        ("ABOVE", "above"),
        ("higher", "above"),
        ("above the target", "above"),
        ("low", "low"),
    ],
)
def test_normalise_height(value: str, expected: str) -> None:
    assert normalise_height(value) == expected


def test_canonical_keys() -> None:
    assert canonical_key("Grasp Keypoint") == "grasp_keypoint"
    assert canonical_key("preContactTile") == "pre_contact_tile"
    assert canonical_key("post-contact height") == "post_contact_height"
    assert canonical_key("reasoning") == "reasoning"


def motion_json(**changes: str) -> str:
    fields = {k: getattr(EXPECTED, k) for k in MOTION_KEYS}
    fields.update(changes)
    return json.dumps({k: v for k, v in fields.items() if v is not None})


@pytest.mark.parametrize(
    ("subtask", "changes", "expected"),
    [
        (
            SWEEP,
            {"grasp_keypoint": "P9"},
            "grasp_keypoint: 'P9' is not a mark drawn on the image; "
            "expected one of the red marks on the broom: P1, P2, P3, P4, P5.",
        ),
        (
            SWEEP,
            {"grasp_keypoint": "Q2"},
            "grasp_keypoint: 'Q2' is a mark on the trash; expected "
            "one of the red marks on the broom",
        ),
        (
            SWEEP,
            {"target_keypoint": "P1"},
            "target_keypoint: 'P1' is a mark on the broom; "
            "expected one of the blue marks on the trash: Q1, Q2, Q3, Q4.",
        ),
        (SWEEP, {"function_keypoint": "Q4"}, "function_keypoint: 'Q4' is a mark on the trash"),
        (SWEEP, {"grasp_keypoint": ""}, "grasp_keypoint is empty, but it is needed here"),
        (SWEEP, {"target_keypoint": "none"}, "target_keypoint is empty, but it is needed here"),
        (
            PUSH,
            {},
            "grasp_keypoint must be \"\" because nothing is grasped in this subtask; got 'P2'.",
        ),
        (
            LIFT,
            {"grasp_keypoint": "P1", "target_keypoint": ""},
            'function_keypoint must be "" because a function keypoint is only given when an '
            "object is grasped and used on an unattached object",
        ),
        (
            LIFT,
            {"function_keypoint": "", "grasp_keypoint": "P1"},
            'target_keypoint must be "" '
            "because there is no unattached object in this subtask; got 'Q1'.",
        ),
        (
            SWEEP,
            {"pre_contact_tile": "f1"},
            "pre_contact_tile 'f1' is not a tile of the 5x5 "
            "grid; expected a tile from a1 to e5 (columns a-e left to right, rows 1-5 bottom to "
            "top)",
        ),
        (SWEEP, {"post_contact_tile": "a6"}, "post_contact_tile 'a6' is not a tile"),
        (
            SWEEP,
            {"pre_contact_height": "low"},
            'pre_contact_height is \'low\'; expected "same" or "above".',
        ),
        (
            SWEEP,
            {"target_angle": "diagonal"},
            "target_angle is 'diagonal'; expected one of "
            "forward, backward, left, right, upward, downward.",
        ),
        (
            SWEEP,
            {"target_angle": None, "pre_contact_tile": None},
            "the JSON lacks the keys pre_contact_tile, target_angle",
        ),
    ],
)
def test_validation_errors_say_what_is_wrong(
    subtask: PlannedSubtask, changes: dict[str, str], expected: str
) -> None:
    markset = scene(subtask.object_grasped or "other", subtask.object_unattached or "other")
    with pytest.raises(ValidationError) as info:
        parse_motion(motion_json(**changes), markset, subtask)
    assert expected in str(info.value)


def test_all_problems_are_reported_at_once() -> None:
    text = motion_json(grasp_keypoint="Q1", pre_contact_tile="z9", target_angle="sideways")
    with pytest.raises(ValidationError) as info:
        parse_motion(text, MARKS, SWEEP)
    assert len(info.value.problems) == 3
    message = reask_message(info.value)
    assert all(p in message for p in info.value.problems)
    assert "```json" in message


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("", "the reply is empty"),
        ("   \n", "the reply is empty"),
        (
            "I cannot help with that.",
            "no JSON in the reply has the expected form; expected one "
            "JSON object with the keys grasp_keypoint",
        ),
        ('```json\n{"grasp_keypoint": "P2", "function_keypoint": ', "no JSON in the reply"),
        ('{"answer": 42, "list": [1, 2]}', "no JSON in the reply has the expected form"),
    ],
)
def test_parse_errors(text: str, expected: str) -> None:
    with pytest.raises(ParseError) as info:
        parse_motion(text, MARKS, SWEEP)
    assert expected in str(info.value)
    assert "could not be read" in reask_message(info.value)


PLAN_TEXT = """The instruction has two parts: first the glasses go into the case, then the
broom sweeps the trash.
```json
[
  {"instruction": "Put the glasses into the glasses case.", "object_grasped": "glasses",
   "object_unattached": "glasses case", "motion_direction": "lift and lower into the case"},
  {"instruction": "Sweep the trash off the table with the broom.", "object_grasped": "Broom",
   "object_unattached": "trash", "motion_direction": "sweep to the right",},
]
```"""


def test_plan_from_fenced_list() -> None:
    plan = parse_plan(PLAN_TEXT)
    assert [s.object_grasped for s in plan] == ["glasses", "Broom"]
    assert plan[1] == PlannedSubtask(
        "Sweep the trash off the table with the broom.", "Broom", "trash", "sweep to the right"
    )


@pytest.mark.parametrize(
    "text",
    [
        '{"subtasks": [{"Instruction": "Close the drawer", "object grasped": "none", '
        '"object_unattached": "drawer", "direction": "push forward"}]}',
        "{'instruction': 'Close the drawer', 'object_grasped': None, 'object_unattached': "
        "'drawer', 'motion_direction': 'push forward'}",
        "Plan:\n- step 1: [{task: 'Close the drawer', grasped: '', unattached: drawer, "
        "motion: push forward}]",
    ],
)
def test_plan_variants(text: str) -> None:
    assert parse_plan(text) == [PlannedSubtask("Close the drawer", "", "drawer", "push forward")]


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (
            '[{"instruction": "Sweep", "object_grasped": "broom", "object_unattached": "Broom"}]',
            "subtask 1 names 'broom' as both object_grasped and object_unattached",
        ),
        (
            '[{"instruction": "Sweep"}, {"instruction": "", "object_grasped": "x"}]',
            "subtask 2 has no instruction",
        ),
        (
            "The plan is empty: []",
            "no JSON in the reply has the expected form; expected a JSON list of subtasks",
        ),
    ],
)
def test_plan_errors(text: str, expected: str) -> None:
    with pytest.raises(ReplyError) as info:
        parse_plan(text)
    assert expected in str(info.value)


def single_scene() -> MarkSet:
    marks = [Mark(label=f"P{i}", x=10 * i, y=10, object="glasses") for i in range(1, 4)]
    marks += [Mark(label=f"Q{i}", x=10 * i, y=50, object="glasses case") for i in range(1, 4)]
    marks += [Mark(label=f"R{i}", x=10 * i, y=90, object="broom") for i in range(1, 4)]
    marks += [Mark(label=f"S{i}", x=10 * i, y=130, object="trash") for i in range(1, 3)]
    return MarkSet(width=500, height=500, marks=marks, grid_rows=5, grid_cols=5, tiles=[])


SINGLE_TEXT = """First the glasses, then the sweep.
```json
[
 {"instruction": "Put the glasses in the case", "object_grasped": "glasses",
  "object_unattached": "glasses case", "motion_direction": "down into the case",
  "grasp_keypoint": "P2", "function_keypoint": "", "target_keypoint": "Q3",
  "pre_contact_tile": "c3", "post_contact_tile": "c3", "pre_contact_height": "above",
  "post_contact_height": "above", "target_angle": "downward"},
 {"instruction": "Sweep the trash", "object_grasped": "the broom", "object_unattached": "trash",
  "motion_direction": "sweep right", "grasp_keypoint": "r1", "function_keypoint": "R3",
  "target_keypoint": "S1", "pre_contact_tile": "a2", "post_contact_tile": "d2",
  "pre_contact_height": "same", "post_contact_height": "same", "target_angle": "right"}
]
```"""


def test_single_query_reply() -> None:
    steps = parse_single(SINGLE_TEXT, single_scene())
    assert [s.object_grasped for s, _ in steps] == ["glasses", "the broom"]
    assert steps[1][1] == MotionReply("R1", "R3", "S1", "a2", "d2", "same", "same", "right")


def test_single_query_errors_name_the_subtask() -> None:
    text = SINGLE_TEXT.replace('"r1"', '"P1"').replace('"trash"', '"rubbish"')
    with pytest.raises(ValidationError) as info:
        parse_single(text, single_scene())
    message = str(info.value)
    assert (
        "subtask 2: object_unattached 'rubbish' has no marks on the image; expected one of "
        "the marked objects: broom, glasses, glasses case, trash" in message
    )
    assert (
        "subtask 2: grasp_keypoint: 'P1' is a mark on the glasses; expected one of the "
        "marks on the broom: R1, R2, R3." in message
    )


@pytest.mark.parametrize(
    ("text", "success"),
    [
        ('The glasses are in the case.\n```json\n{"success": true, "reason": "inside"}\n```', True),
        ("{'success': False, 'reason': 'the drawer is still open'}", False),
        ('{"Success": "yes"}', True),
        ("The lid is still open, so no.", False),
        ("Yes.", True),
    ],
)
def test_check_verdicts(text: str, success: bool) -> None:
    assert parse_check(text).success is success


def test_check_without_verdict_fails() -> None:
    with pytest.raises(ParseError):
        parse_check("The image is blurry.")


def test_target_angles_match_the_task_contract() -> None:
    from moka_rt.sim.tasks.base import TARGET_ANGLES as TASK_ANGLES

    assert TASK_ANGLES == TARGET_ANGLES


def test_relaxed_json_limits() -> None:
    with pytest.raises(ParseError, match="nested deeper than"):
        relaxed_json.loads("[" * 100 + "]" * 100)
    with pytest.raises(ParseError, match="at most"):
        relaxed_json.find_values("x" * (relaxed_json.MAX_TEXT + 1))
    assert relaxed_json.loads("{'a': [1, 2,], b: True, // c\n 'd': None}") == {
        "a": [1, 2],
        "b": True,
        "d": None,
    }


# ---------------------------------------------------------------------------------------------
# Generated replies

json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers()
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(), inner, max_size=4),
    max_leaves=12,
)
FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FAST
@given(json_values)
def test_standard_json_reads_like_json_loads(value: object) -> None:
    text = json.dumps(value)
    assert relaxed_json.loads(text) == json.loads(text)


def _call_every_parser(text: str) -> None:
    for parse in (
        lambda t: parse_motion(t, MARKS, SWEEP),
        lambda t: parse_motion(t, scene("", "drawer"), PUSH),
        parse_plan,
        lambda t: parse_single(t, single_scene()),
        parse_check,
    ):
        try:
            result = parse(text)
        except ReplyError:
            continue
        assert result is not None


@FAST
@given(st.text(alphabet=st.characters(codec="utf-8"), max_size=300))
def test_arbitrary_text_gives_a_result_or_a_reply_error(text: str) -> None:
    _call_every_parser(text)


@FAST
@given(st.text(alphabet="{}[]\",:'/#*\n `PQabc12 truenulNoe-", max_size=200))
def test_json_like_noise_gives_a_result_or_a_reply_error(text: str) -> None:
    _call_every_parser(text)


@FAST
@given(json_values)
def test_arbitrary_json_values_give_a_result_or_a_reply_error(value: object) -> None:
    _call_every_parser(json.dumps(value))
    _call_every_parser(f"```json\n{json.dumps(value)}\n```")


@FAST
@given(
    st.sampled_from([*sorted(REAL_REPLIES), "plan", "single"]),
    st.lists(
        st.tuples(
            st.integers(0, 2000),
            st.sampled_from(["delete", "insert", "replace"]),
            st.sampled_from([*list("{}[]\",:'/#*\n `Px1"), "//", "```", "null"]),
        ),
        min_size=1,
        max_size=6,
    ),
)
def test_mutated_replies_give_a_result_or_a_reply_error(name: str, edits: list) -> None:
    text = {"plan": PLAN_TEXT, "single": SINGLE_TEXT}.get(name) or REAL_REPLIES[name]
    for position, kind, piece in edits:
        at = position % (len(text) + 1)
        if kind == "delete":
            text = text[:at] + text[at + len(piece) :]
        elif kind == "insert":
            text = text[:at] + piece + text[at:]
        else:
            text = text[:at] + piece + text[at + 1 :]
    _call_every_parser(text)


def _spell(rng_choice: st.DrawFn, value: str, variants: dict[str, list[str]]) -> str:
    return rng_choice(st.sampled_from([value, *variants.get(value, [])]))


ANGLE_SPELLINGS = {
    "upward": ["up", "Upwards"],
    "downward": ["down", "DOWN"],
    "forward": ["front", "forwards"],
    "backward": ["back", "backwards"],
    "left": ["Left", "leftward"],
    "right": ["RIGHT", "rightwards"],
}


@st.composite
def valid_replies(draw: st.DrawFn) -> tuple[str, MotionReply]:
    grasp = draw(st.sampled_from(["P1", "P2", "P3", "P4", "P5"]))
    function = draw(st.sampled_from(["", "P1", "P5"]))
    target = draw(st.sampled_from(["Q1", "Q2", "Q3", "Q4"]))
    tiles = [f"{c}{r}" for c in "abcde" for r in range(1, 6)]
    pre, post = draw(st.sampled_from(tiles)), draw(st.sampled_from(tiles))
    heights = (draw(st.sampled_from(["same", "above"])), draw(st.sampled_from(["same", "above"])))
    angle = draw(st.sampled_from(TARGET_ANGLES))
    expected = MotionReply(grasp, function, target, pre, post, heights[0], heights[1], angle)
    spelled = {
        "grasp_keypoint": draw(st.sampled_from([grasp, grasp.lower(), f"{grasp[0]} {grasp[1]}"])),
        "function_keypoint": function or draw(st.sampled_from(["", "none", "N/A", None])),
        "target_keypoint": draw(st.sampled_from([target, target.lower()])),
        "pre_contact_tile": draw(st.sampled_from([pre, pre.upper()])),
        "post_contact_tile": draw(st.sampled_from([post, f"tile {post}"])),
        "pre_contact_height": draw(st.sampled_from([heights[0], heights[0].title()])),
        "post_contact_height": heights[1],
        "target_angle": _spell(draw, angle, ANGLE_SPELLINGS),
    }
    style = draw(st.sampled_from(["json", "python", "trailing", "commented"]))
    if style == "json":
        body = json.dumps(spelled, indent=draw(st.sampled_from([None, 2])))
    elif style == "python":
        body = repr(spelled)
    elif style == "trailing":
        body = json.dumps(spelled)[:-1] + ",}"
    else:
        body = (
            "{\n"
            + "".join(f"  {json.dumps(k)}: {json.dumps(v)}, // {k}\n" for k, v in spelled.items())
            + "}"
        )
    prose = draw(st.sampled_from(["", "Let me think step by step. The handle is best.\n"]))
    fence = draw(st.booleans())
    text = (
        prose
        + (f"```json\n{body}\n```" if fence else body)
        + draw(st.sampled_from(["", "\nThat is my answer."]))
    )
    return text, expected


@FAST
@given(valid_replies())
def test_generated_valid_replies_parse_exactly(case: tuple[str, MotionReply]) -> None:
    text, expected = case
    assert parse_motion(text, MARKS, SWEEP) == expected


def test_error_message_of_the_validation_error_lists_problems_in_order() -> None:
    error = ValidationError(["first problem.", "second problem."])
    assert str(error) == "first problem. second problem."
    assert error.problems == ("first problem.", "second problem.")


def test_motion_keys_are_complete() -> None:
    assert set(MOTION_KEYS) == set(MotionReply.__struct_fields__)


@pytest.mark.parametrize(
    "text",
    [
        "[" * 40_000,
        "{a:" * 15_000,
        "[a" * 20_000,
        '{"a":"' * 8_000,
        "\n" * 40_000,
        "[{'a': [" * 6_000,
        "- a: b\n" * 6_000,
        "```" * 15_000,
    ],
)
def test_pathological_replies_are_rejected_quickly(text: str) -> None:
    start = time.perf_counter()
    for parse in (lambda t: parse_motion(t, MARKS, SWEEP), parse_plan):
        with pytest.raises(ReplyError):
            parse(text)
    assert time.perf_counter() - start < 2.0
