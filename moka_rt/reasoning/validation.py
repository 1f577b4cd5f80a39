"""Check a normalised reply against what was drawn and what the subtask says.

The motion rules (DESIGN.md section 1, step 5): keypoint labels must be marks that were drawn,
on the right object (grasp and function keypoints on the grasped object, the red ``P`` marks;
the target keypoint on the unattached object, the blue ``Q`` marks); tiles must lie on the grid;
a grasp keypoint iff something is grasped, a function keypoint only when both objects are set, a
target keypoint iff an unattached object is set; heights are ``same`` or ``above``; the target
angle is one of :data:`TARGET_ANGLES`. Every problem found is reported at once.
"""

from __future__ import annotations

import re
import string
from collections.abc import Mapping, Sequence
from typing import Any

from moka_rt.msgs import MarkSet, MotionReply, PlannedSubtask
from moka_rt.reasoning.errors import ValidationError

TARGET_ANGLES = ("forward", "backward", "left", "right", "upward", "downward")
"""The allowed target angles, the same tuple as ``moka_rt.sim.tasks.base.TARGET_ANGLES``."""
HEIGHTS = ("same", "above")
MOTION_KEYS = (
    "grasp_keypoint",
    "function_keypoint",
    "target_keypoint",
    "pre_contact_tile",
    "post_contact_tile",
    "pre_contact_height",
    "post_contact_height",
    "target_angle",
)
PLAN_KEYS = ("instruction", "object_grasped", "object_unattached", "motion_direction")

_ARTICLES = re.compile(r"^(?:the|a|an)\s+", re.IGNORECASE)


def object_key(name: str) -> str:
    """An object name compared loosely: lower case, single spaces, no leading article."""
    return _ARTICLES.sub("", " ".join(name.lower().replace("_", " ").split()))


def labels_on(markset: MarkSet, object_name: str, prefix: str | None) -> list[str]:
    """Labels of the marks on ``object_name``; when no mark names that object, the marks whose
    label starts with ``prefix`` (``P`` grasped, ``Q`` unattached), if a prefix is given."""
    if not object_name:
        return []
    wanted = object_key(object_name)
    named = [m.label for m in markset.marks if object_key(m.object) == wanted]
    if named or prefix is None:
        return named
    return [m.label for m in markset.marks if m.label.upper().startswith(prefix)]


def tile_names(markset: MarkSet) -> list[str]:
    """The grid's tile names: those drawn, or chess-style names from the grid size."""
    if markset.tiles:
        return [t.name for t in markset.tiles]
    columns = string.ascii_lowercase[: markset.grid_cols]
    return [f"{c}{r}" for r in range(1, markset.grid_rows + 1) for c in columns]


def describe_grid(markset: MarkSet) -> str:
    """The grid in words, as the prompts and the error messages name it."""
    last_col = string.ascii_lowercase[max(markset.grid_cols, 1) - 1]
    return (
        f"a1 to {last_col}{markset.grid_rows} (columns a-{last_col} left to right, "
        f"rows 1-{markset.grid_rows} bottom to top)"
    )


def _listing(labels: Sequence[str]) -> str:
    return ", ".join(labels) if labels else "none are drawn"


def _object_of(markset: MarkSet, label: str) -> str:
    return next((m.object for m in markset.marks if m.label == label), "")


def _keypoint_problems(
    fields: Mapping[str, str], markset: MarkSet, grasped: str, unattached: str, single: bool
) -> list[str]:
    prefix_p, prefix_q = (None, None) if single else ("P", "Q")
    shown_p, shown_q = _ARTICLES.sub("", grasped), _ARTICLES.sub("", unattached)
    on_grasped = labels_on(markset, grasped, prefix_p)
    on_unattached = labels_on(markset, unattached, prefix_q)
    where_p = "the marks" if single else "the red marks"
    where_q = "the marks" if single else "the blue marks"
    rules = (
        ("grasp_keypoint", grasped, on_grasped, f"{where_p} on the {shown_p}", bool(grasped)),
        ("function_keypoint", grasped, on_grasped, f"{where_p} on the {shown_p}", False),
        (
            "target_keypoint",
            unattached,
            on_unattached,
            f"{where_q} on the {shown_q}",
            bool(unattached),
        ),
    )
    problems: list[str] = []
    for key, owner, allowed, where, required in rules:
        label = fields.get(key, "")
        applies = bool(owner) and (key != "function_keypoint" or bool(grasped and unattached))
        if not applies:
            if label:
                why = {
                    "grasp_keypoint": "nothing is grasped in this subtask",
                    "function_keypoint": "a function keypoint is only given when an object is "
                    "grasped and used on an unattached object",
                    "target_keypoint": "there is no unattached object in this subtask",
                }[key]
                problems.append(f'{key} must be "" because {why}; got {label!r}.')
            continue
        if not label:
            if required:
                problems.append(
                    f"{key} is empty, but it is needed here; expected one of {where}: "
                    f"{_listing(allowed)}."
                )
            continue
        if label not in allowed:
            owner_of = _object_of(markset, label)
            found = (
                f"{label!r} is a mark on the {owner_of}"
                if owner_of
                else (f"{label!r} is not a mark drawn on the image")
            )
            problems.append(f"{key}: {found}; expected one of {where}: {_listing(allowed)}.")
    return problems


def _waypoint_problems(fields: Mapping[str, str], markset: MarkSet) -> list[str]:
    problems: list[str] = []
    tiles = set(tile_names(markset))
    grid = f"{markset.grid_cols}x{markset.grid_rows}"
    for phase in ("pre_contact", "post_contact"):
        tile = fields.get(f"{phase}_tile", "")
        if tile and tile not in tiles:
            waypoint = phase.replace("_", "-")
            problems.append(
                f"{phase}_tile {tile!r} is not a tile of the {grid} grid; expected a tile from "
                f'{describe_grid(markset)}, or "" when there is no {waypoint} waypoint.'
            )
        height = fields.get(f"{phase}_height", "")
        if height not in HEIGHTS and not (height == "" and not tile):
            problems.append(f'{phase}_height is {height!r}; expected "same" or "above".')
    angle = fields.get("target_angle", "")
    if angle not in TARGET_ANGLES:
        problems.append(f"target_angle is {angle!r}; expected one of {', '.join(TARGET_ANGLES)}.")
    return problems


def _missing_keys(fields: Mapping[str, str], grasped: str, unattached: str) -> list[str]:
    optional = {"function_keypoint"}
    if not grasped:
        optional.add("grasp_keypoint")
    if not unattached:
        optional.add("target_keypoint")
    missing = [k for k in MOTION_KEYS if k not in fields and k not in optional]
    if not missing:
        return []
    return [
        f"the JSON lacks the keys {', '.join(missing)}; expected all of {', '.join(MOTION_KEYS)}."
    ]


def motion_problems(
    fields: Mapping[str, str], markset: MarkSet, subtask: PlannedSubtask, *, single: bool = False
) -> list[str]:
    """Every rule a normalised motion reply breaks (empty when it is valid)."""
    grasped, unattached = subtask.object_grasped, subtask.object_unattached
    return (
        _missing_keys(fields, grasped, unattached)
        + _keypoint_problems(fields, markset, grasped, unattached, single)
        + _waypoint_problems(fields, markset)
    )


def to_motion_reply(fields: Mapping[str, str]) -> MotionReply:
    """A MotionReply from normalised fields that passed :func:`motion_problems`."""
    values = {k: fields[k] for k in MOTION_KEYS if fields.get(k)}
    for phase in ("pre_contact", "post_contact"):
        values.setdefault(f"{phase}_height", "same")
    return MotionReply(**values)


def validate_motion(
    fields: Mapping[str, str], markset: MarkSet, subtask: PlannedSubtask
) -> MotionReply:
    """The MotionReply for normalised ``fields``, or ValidationError naming every problem."""
    problems = motion_problems(fields, markset, subtask)
    if problems:
        raise ValidationError(problems)
    return to_motion_reply(fields)


def subtask_problems(item: Any, number: int) -> list[str]:
    """What is wrong with one normalised plan entry (numbered from 1 in messages)."""
    if not isinstance(item, Mapping):
        return [
            f"subtask {number} is {type(item).__name__} {item!r}; expected an object with keys "
            f"{', '.join(PLAN_KEYS)}."
        ]
    problems = []
    if not item.get("instruction"):
        problems.append(f"subtask {number} has no instruction; expected a short sentence.")
    grasped, unattached = item.get("object_grasped", ""), item.get("object_unattached", "")
    if grasped and object_key(grasped) == object_key(unattached):
        problems.append(
            f"subtask {number} names {grasped!r} as both object_grasped and object_unattached; "
            'an object is either held or acted upon, and either may be "".'
        )
    return problems


def validate_plan(items: Any) -> list[PlannedSubtask]:
    """PlannedSubtasks from a normalised plan list, or ValidationError naming every problem."""
    if not isinstance(items, list) or not items:
        keys = ", ".join(PLAN_KEYS)
        raise ValidationError(
            [f"the plan must be a non-empty JSON list of subtasks, each with {keys}."]
        )
    problems = [p for number, item in enumerate(items, 1) for p in subtask_problems(item, number)]
    if problems:
        raise ValidationError(problems)
    return [PlannedSubtask(**{k: item.get(k, "") for k in PLAN_KEYS}) for item in items]


def validate_single(items: Any, markset: MarkSet) -> list[tuple[PlannedSubtask, MotionReply]]:
    """Plan entries with their motions, from the normalised list of a no-hierarchy reply."""
    plan = validate_plan(items)
    marked = sorted({m.object for m in markset.marks})
    known = {object_key(name) for name in marked}
    problems: list[str] = []
    for number, (subtask, item) in enumerate(zip(plan, items, strict=True), 1):
        for key in ("object_grasped", "object_unattached"):
            name = getattr(subtask, key)
            if name and object_key(name) not in known:
                problems.append(
                    f"subtask {number}: {key} {name!r} has no marks on the image; expected one "
                    f'of the marked objects: {", ".join(marked) or "none"}, or "".'
                )
        problems.extend(
            f"subtask {number}: {p}" for p in motion_problems(item, markset, subtask, single=True)
        )
    if problems:
        raise ValidationError(problems)
    return [(subtask, to_motion_reply(item)) for subtask, item in zip(plan, items, strict=True)]
