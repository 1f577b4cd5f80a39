"""Normalise the keys and values of a VLM reply to the canonical spelling of the prompts.

Keys: case, spacing, camelCase and synonyms (``"Grasp Keypoint"``, ``graspPoint`` ->
``grasp_keypoint``). Values: labels ``"p 1"`` -> ``P1``, tiles ``"A1"`` -> ``a1``, heights
``"higher"`` -> ``above``, angles ``up`` -> ``upward``, ``front`` -> ``forward``, and the many
ways of saying "nothing" (``None``, ``"n/a"``, ``"none"``) -> ``""``. A value that cannot be
recognised is kept as written, for validation to name in its message.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from typing import Any

from moka_rt.reasoning.validation import MOTION_KEYS

_KEY_SYNONYMS = {
    "grasp_keypoint": ("grasp", "grasppoint", "graspingkeypoint", "graspingpoint", "graspkp"),
    "function_keypoint": ("function", "functionpoint", "functionalkeypoint", "functionkp"),
    "target_keypoint": ("target", "targetpoint", "targetkp"),
    "pre_contact_tile": ("precontact", "pretile", "precontactwaypoint", "precontactpoint"),
    "post_contact_tile": ("postcontact", "posttile", "postcontactwaypoint", "postcontactpoint"),
    "pre_contact_height": ("preheight", "precontactwaypointheight"),
    "post_contact_height": ("postheight", "postcontactwaypointheight"),
    "target_angle": ("angle", "orientation", "targetorientation", "targetdirection"),
    "instruction": ("task", "subtask", "step", "description"),
    "object_grasped": ("grasped", "grasp_object", "graspedobject", "objecttograsp", "objectheld"),
    "object_unattached": ("unattached", "unattachedobject", "targetobject"),
    "motion_direction": ("direction", "motion", "movement", "motiondescription"),
}
_KEYS = {
    re.sub(r"[^a-z0-9]", "", alias): key
    for key, aliases in _KEY_SYNONYMS.items()
    for alias in (key, *aliases)
}
_EMPTY = {
    "",
    "none",
    "null",
    "n/a",
    "na",
    "nil",
    "-",
    "--",
    "empty",
    "nothing",
    "not applicable",
    "not needed",
    "no",
    "false",
    "[]",
}
_LABEL = re.compile(r"^(?:key ?point|point|mark|label)?\s*([a-z])\s*[-_#]?\s*0*(\d+)$")
_TILE = re.compile(r"^(?:tile|cell|square)?\s*([a-z])\s*[-_]?\s*0*(\d+)$")
_ANGLES = {
    "forward": ("forward", "forwards", "front", "ahead"),
    "backward": ("backward", "backwards", "back"),
    "left": ("left", "leftward", "leftwards"),
    "right": ("right", "rightward", "rightwards"),
    "upward": ("upward", "upwards", "up"),
    "downward": ("downward", "downwards", "down"),
}
_ANGLE_WORDS = {word: angle for angle, words in _ANGLES.items() for word in words}
_FILLER = {"the", "to", "toward", "towards", "direction", "pointing", "facing", "point", "points"}
_HEIGHT_WORDS = {
    "above": "above",
    "high": "above",
    "raised": "above",
    "higher": "above",
    "over": "above",
    "up": "above",
    "upward": "above",
    "same": "same",
    "level": "same",
    "equal": "same",
}


def canonical_key(key: str) -> str:
    """The canonical field name for ``key`` (case, spacing, camelCase, synonyms), else ``key``."""
    flat = re.sub(r"[^a-z0-9]", "", re.sub(r"(?<=[a-z])(?=[A-Z])", "_", str(key)).lower())
    return _KEYS.get(flat, str(key))


def _text(value: Any) -> str:
    if isinstance(value, list) and len(value) == 1:
        value = value[0]
    if value is None or value is False or value == []:
        return ""
    text = str(value).strip().strip("\"'`*.[]()<>").strip()
    return "" if text.lower() in _EMPTY else text


def normalise_label(value: Any) -> str:
    """``"p 1"``, ``"P-1"``, ``"point P1"`` -> ``"P1"``; empties -> ``""``; others as written."""
    text = _text(value)
    match = _LABEL.match(text.lower())
    return f"{match.group(1).upper()}{match.group(2)}" if match else text


def normalise_tile(value: Any) -> str:
    """``"A1"``, ``"tile a 1"`` -> ``"a1"``; empties -> ``""``; others as written."""
    text = _text(value)
    match = _TILE.match(text.lower())
    return f"{match.group(1)}{match.group(2)}" if match else text


def _words(value: Any) -> list[str]:
    return re.sub(r"[^a-z0-9+]+", " ", _text(value).lower()).split()


def normalise_height(value: Any) -> str:
    """``"Above"``, ``"higher"`` -> ``"above"``; ``"same height"`` -> ``"same"``."""
    found = {_HEIGHT_WORDS[w] for w in _words(value) if w in _HEIGHT_WORDS}
    return found.pop() if len(found) == 1 else _text(value)


def normalise_angle(value: Any) -> str:
    """``"up"`` -> ``"upward"``, ``"Backwards"`` -> ``"backward"``, ``"front"`` -> ``"forward"``."""
    words = [w for w in _words(value) if w not in _FILLER]
    found = {_ANGLE_WORDS.get(w, "") for w in words}
    return found.pop() if len(found) == 1 and "" not in found else _text(value)


_NORMALISERS: dict[str, Callable[[Any], str]] = {
    "grasp_keypoint": normalise_label,
    "function_keypoint": normalise_label,
    "target_keypoint": normalise_label,
    "pre_contact_tile": normalise_tile,
    "post_contact_tile": normalise_tile,
    "pre_contact_height": normalise_height,
    "post_contact_height": normalise_height,
    "target_angle": normalise_angle,
    "instruction": lambda v: "" if v is None else str(v).strip(),
    "object_grasped": _text,
    "object_unattached": _text,
    "motion_direction": lambda v: "" if v is None else str(v).strip(),
}


def normalise_fields(raw: Mapping[Any, Any], keys: tuple[str, ...]) -> dict[str, str]:
    """The canonical fields among ``keys`` of a reply object; other keys are dropped."""
    fields: dict[str, str] = {}
    for key, value in raw.items():
        name = canonical_key(key)
        if name in keys:
            fields[name] = _NORMALISERS[name](value)
    return fields


def normalise_motion(raw: Mapping[Any, Any]) -> dict[str, str]:
    """Canonical motion fields of a reply object; unknown keys are dropped."""
    return normalise_fields(raw, MOTION_KEYS)
