"""Turn a VLM's reply text into a plan, a motion or a check verdict.

Finds the JSON in the reply (prose around it, code fences, comments, trailing commas, single
quotes, Python literals: see :mod:`relaxed_json`), normalises keys and values (case, spacing,
synonyms such as ``up`` -> ``upward``, ``"p 1"`` -> ``P1``, ``"A1"`` -> ``a1``, ``"n/a"`` -> ``""``)
and validates the result (:mod:`validation`). Every failure is a :class:`ReplyError` whose
message can be sent back to the VLM with :func:`reask_message`.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

from moka_rt.msgs import MarkSet, MotionReply, PlannedSubtask
from moka_rt.reasoning import validation
from moka_rt.reasoning.errors import ParseError, ReplyError, ValidationError
from moka_rt.reasoning.normalise import (
    canonical_key,
    normalise_angle,
    normalise_fields,
    normalise_height,
    normalise_label,
    normalise_motion,
    normalise_tile,
)
from moka_rt.reasoning.relaxed_json import find_values
from moka_rt.reasoning.validation import MOTION_KEYS, PLAN_KEYS

__all__ = [
    "CheckVerdict",
    "ParseError",
    "ReplyError",
    "ValidationError",
    "canonical_key",
    "normalise_angle",
    "normalise_height",
    "normalise_label",
    "normalise_motion",
    "normalise_tile",
    "parse_check",
    "parse_motion",
    "parse_plan",
    "parse_single",
    "reask_message",
]


class CheckVerdict(NamedTuple):
    """A VLM's answer to a success check."""

    success: bool
    reason: str


def _is_motion(value: Any) -> bool:
    return isinstance(value, Mapping) and any(canonical_key(k) in MOTION_KEYS for k in value)


def _unwrap(value: Any, accept: Callable[[Any], bool]) -> Any:
    """``value``, or the one accepted thing it wraps ({"reply": {...}}, [{...}])."""
    if accept(value):
        return value
    inner = list(value.values()) if isinstance(value, Mapping) else value
    if isinstance(inner, list):
        accepted = [v for v in inner if accept(v)]
        if len(accepted) == 1:
            return accepted[0]
    return None


def _select(text: str, accept: Callable[[Any], bool], expected: str) -> Any:
    """The last accepted JSON value of the reply, those in code fences preferred."""
    if not isinstance(text, str) or not text.strip():
        raise ParseError(f"the reply is empty; expected {expected}.")
    found = find_values(text)
    for group in ([f for f in found if f.fenced], [f for f in found if not f.fenced]):
        for candidate in reversed(group):
            value = _unwrap(candidate.value, accept)
            if value is not None:
                return value
    raise ParseError(f"no JSON in the reply has the expected form; expected {expected}.")


_LINE = re.compile(
    r"^[ \t>*-]*[\"'`]?([A-Za-z_][A-Za-z_ ]*?)[\"'`]?[ \t]*[:=][ \t]*(.+?)[ \t]*,?[ \t]*$",
    re.MULTILINE,
)


def _motion_from_lines(text: str) -> dict[str, str]:
    """Motion fields written as ``key: value`` lines when the reply has no JSON."""
    pairs = {m.group(1): m.group(2).strip("\"'`") for m in _LINE.finditer(text)}
    return {k: v for k, v in pairs.items() if canonical_key(k) in MOTION_KEYS}


_MOTION_EXPECTED = "one JSON object with the keys " + ", ".join(MOTION_KEYS)


def motion_fields(text: str) -> dict[str, str]:
    """The normalised motion fields of a reply, before validation."""
    try:
        raw = _select(text, _is_motion, _MOTION_EXPECTED)
    except ParseError:
        raw = _motion_from_lines(text) if isinstance(text, str) else {}
        if not raw:
            raise
    return normalise_motion(raw)


def parse_motion(text: str, markset: MarkSet, subtask: PlannedSubtask) -> MotionReply:
    """The validated motion of a low-level reply to the query for ``subtask`` on ``markset``."""
    return validation.validate_motion(motion_fields(text), markset, subtask)


def _is_step(value: Any) -> bool:
    return isinstance(value, Mapping) and any(canonical_key(k) == "instruction" for k in value)


def _is_plan(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(_is_step(v) for v in value)


def _plan_items(text: str, extra: tuple[str, ...] = ()) -> list[dict[str, str]]:
    keys = PLAN_KEYS + extra
    expected = "a JSON list of subtasks, each an object with the keys " + ", ".join(keys)
    try:
        items = _select(text, _is_plan, expected)
    except ParseError:
        items = [_select(text, _is_step, expected)]
    return [normalise_fields(item, keys) for item in items]


def parse_plan(text: str) -> list[PlannedSubtask]:
    """The validated subtask list of a high-level reply."""
    return validation.validate_plan(_plan_items(text))


def parse_single(text: str, markset: MarkSet) -> list[tuple[PlannedSubtask, MotionReply]]:
    """Subtasks with their motions, from a reply to the no-hierarchy query."""
    return validation.validate_single(_plan_items(text, MOTION_KEYS), markset)


_VERDICT_KEYS = ("success", "succeeded", "successful", "done", "completed", "answer", "result")
_YES = {"yes", "true", "success", "succeeded", "done", "completed", "1"}
_NO = {"no", "false", "failure", "failed", "0"}


def _verdict(value: Any) -> bool | None:
    word = str(value).strip().lower().rstrip(".!")
    return True if word in _YES else False if word in _NO else None


def parse_check(text: str) -> CheckVerdict:
    """The verdict of a yes/no success check: a JSON ``{"success": ...}``, else a final yes/no."""

    def has_verdict(value: Any) -> bool:
        return isinstance(value, Mapping) and any(
            str(k).lower() in _VERDICT_KEYS and _verdict(v) is not None for k, v in value.items()
        )

    expected = 'a JSON object {"success": true or false, "reason": "..."}'
    try:
        found = _select(text, has_verdict, expected)
    except ParseError:
        words = re.findall(r"\b(yes|no)\b", text.lower()) if isinstance(text, str) else []
        if not words:
            raise
        return CheckVerdict(words[-1] == "yes", text.strip()[-200:])
    success = next(
        _verdict(v)
        for k, v in found.items()
        if str(k).lower() in _VERDICT_KEYS and _verdict(v) is not None
    )
    return CheckVerdict(bool(success), str(found.get("reason", "")))


def reask_message(error: ReplyError) -> str:
    """The follow-up message that asks the VLM to correct a reply that failed with ``error``."""
    kind = "could not be read" if isinstance(error, ParseError) else "breaks the rules"
    return (
        f"Your previous reply {kind}: {error} "
        "Please answer again for the same image and subtask. Keep what was right, fix the "
        "problems listed, and end your reply with the complete corrected JSON in a ```json "
        "code block, in exactly the format described above."
    )
