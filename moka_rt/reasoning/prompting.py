"""Build the VLM requests of MOKA from the prompt templates in ``prompts/``.

Templates are plain markdown with ``{name}`` placeholders (only ``{identifier}`` is a
placeholder, so JSON braces in a template stay as they are). The low-level prompt is made of
parts so that the ablations can drop one: ``motion/input.md`` (what the image shows),
``motion/definitions.md`` (what each keypoint and waypoint means; dropped without point
descriptions), ``motion/output.md`` (the JSON format) and ``motion/cot.md`` (the step-by-step
paragraph; replaced by ``motion/no_cot.md`` without chain-of-thought). Without the hierarchy,
:func:`single_query_request` asks for the plan and every subtask's motion in one JSON list.
"""

from __future__ import annotations

import importlib.resources
import json
import os
import re
from collections.abc import Iterable, Mapping
from functools import cache
from pathlib import Path

from moka_rt.msgs import MarkSet, PlannedSubtask
from moka_rt.reasoning.errors import ReplyError
from moka_rt.reasoning.examples import Example
from moka_rt.reasoning.replies import reask_message
from moka_rt.reasoning.validation import describe_grid, labels_on
from moka_rt.reasoning.vlm.base import ImagePart, Message, TextPart, VLMRequest


def _prompts_dir() -> Path:
    """``$MOKA_RT_PROMPTS``, else the repository's ``prompts/`` (an editable install), else the
    ``prompts`` folder installed next to the package."""
    if os.environ.get("MOKA_RT_PROMPTS"):
        return Path(os.environ["MOKA_RT_PROMPTS"])
    repo = Path(__file__).resolve().parents[2] / "prompts"
    if repo.is_dir():
        return repo
    try:
        return Path(str(importlib.resources.files("prompts")))
    except ModuleNotFoundError:
        return repo


PROMPTS_DIR = _prompts_dir()
"""Where the prompt templates are read from."""

_PLACEHOLDER = re.compile(r"\{([a-z][a-z0-9_]*)\}")


class PromptError(Exception):
    """A prompt template that is missing or asks for a value that was not given."""


@cache
def _read(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8").strip()
    except OSError as exc:
        raise PromptError(f"prompt template {path} cannot be read: {exc.strerror}") from None


def render(template: str, values: Mapping[str, object], name: str = "template") -> str:
    """``template`` with each ``{key}`` replaced by ``values[key]``."""

    def substitute(match: re.Match[str]) -> str:
        key = match.group(1)
        if key not in values:
            raise PromptError(
                f"{name} uses {{{key}}}, which is not given; given: {', '.join(sorted(values))}"
            )
        return str(values[key])

    return _PLACEHOLDER.sub(substitute, template)


def template(name: str, prompts_dir: Path = PROMPTS_DIR, **values: object) -> str:
    """The rendered template ``prompts_dir / name``."""
    path = prompts_dir / name
    return render(_read(path), values, str(path))


def _subtask_json(subtask: PlannedSubtask) -> str:
    fields = ("instruction", "object_grasped", "object_unattached", "motion_direction")
    return json.dumps({k: getattr(subtask, k) for k in fields}, indent=2)


def _labels(labels: list[str]) -> str:
    return ", ".join(labels)


def describe_marks(markset: MarkSet, subtask: PlannedSubtask | None = None) -> str:
    """What the marks on the image are, in words: per role for a subtask, else per object."""
    if subtask is None:
        objects = sorted({m.object for m in markset.marks})
        groups = [
            f"{_labels([m.label for m in markset.marks if m.object == o])} on the {o}"
            for o in objects
        ]
        return "marks " + "; ".join(groups) if groups else "no marks"
    parts = []
    for colour, prefix, name, role in (
        ("red", "P", subtask.object_grasped, "grasped"),
        ("blue", "Q", subtask.object_unattached, "unattached"),
    ):
        labels = labels_on(markset, name, prefix)
        if name and labels:
            parts.append(f"{colour} marks {_labels(labels)} on the {name} (the {role} object)")
        elif name:
            parts.append(f"no {colour} marks: the {name} (the {role} object) was not found")
        else:
            parts.append(f"no {colour} marks, as no object is {role}")
    return " and ".join(parts)


def _grid_values(markset: MarkSet) -> dict[str, object]:
    return {
        "grid": describe_grid(markset),
        "grid_rows": markset.grid_rows,
        "grid_cols": markset.grid_cols,
    }


def _system(*names: str, prompts_dir: Path) -> Message:
    text = "\n\n".join(template(n, prompts_dir) for n in names)
    return Message("system", (TextPart(text),))


def _motion_query(subtask: PlannedSubtask, markset: MarkSet | None, prompts_dir: Path) -> str:
    if markset is None:
        values = {
            "marks": "red P marks and blue Q marks",
            "grid": "a chess-style grid",
            "grid_rows": "several",
            "grid_cols": "several",
        }
    else:
        values = {"marks": describe_marks(markset, subtask), **_grid_values(markset)}
    return template("motion/query.md", prompts_dir, subtask_json=_subtask_json(subtask), **values)


def plan_request(
    instruction: str, image_png: bytes, *, prompts_dir: Path = PROMPTS_DIR
) -> VLMRequest:
    """The high-level query: split ``instruction`` into subtasks, looking at ``image_png``."""
    text = template("plan.md", prompts_dir, instruction=instruction)
    return VLMRequest((Message("user", (TextPart(text), ImagePart(image_png))),), "plan")


def motion_request(
    subtask: PlannedSubtask,
    annotated_png: bytes,
    markset: MarkSet,
    *,
    point_descriptions: bool = True,
    chain_of_thought: bool = True,
    examples: Iterable[Example] = (),
    prompts_dir: Path = PROMPTS_DIR,
) -> VLMRequest:
    """The low-level query for one subtask on its annotated image.

    Each example is sent as a user turn (its subtask and annotated image) followed by an
    assistant turn (the reply that succeeded), before the query itself.
    """
    parts = ["motion/input.md"]
    if point_descriptions:
        parts.append("motion/definitions.md")
    parts.append("motion/output.md")
    parts.append("motion/cot.md" if chain_of_thought else "motion/no_cot.md")
    messages = [_system(*parts, prompts_dir=prompts_dir)]
    for example in examples:
        query = _motion_query(example.subtask, example.markset, prompts_dir)
        messages.append(Message("user", (TextPart(query), ImagePart(example.image_png))))
        messages.append(Message("assistant", (TextPart(example.reply_text),)))
    query = _motion_query(subtask, markset, prompts_dir)
    messages.append(Message("user", (TextPart(query), ImagePart(annotated_png))))
    return VLMRequest(tuple(messages), "motion")


def single_query_request(
    instruction: str,
    annotated_png: bytes,
    markset: MarkSet,
    *,
    point_descriptions: bool = True,
    chain_of_thought: bool = True,
    prompts_dir: Path = PROMPTS_DIR,
) -> VLMRequest:
    """The no-hierarchy ablation: plan and every subtask's motion in one query, on an image
    with every object's marks; the reply is a JSON list read by ``parse_single``."""
    parts = ["single.md"]
    if point_descriptions:
        parts.append("motion/definitions.md")
    parts.append("single_output.md")
    parts.append("single_cot.md" if chain_of_thought else "motion/no_cot.md")
    text = template(
        "single_query.md",
        prompts_dir,
        instruction=instruction,
        marks=describe_marks(markset),
        **_grid_values(markset),
    )
    messages = (
        _system(*parts, prompts_dir=prompts_dir),
        Message("user", (TextPart(text), ImagePart(annotated_png))),
    )
    return VLMRequest(messages, "single")


def check_request(
    instruction: str, before_png: bytes, after_png: bytes, *, prompts_dir: Path = PROMPTS_DIR
) -> VLMRequest:
    """The yes/no success check of a subtask on before/after images."""
    text = template("check.md", prompts_dir, instruction=instruction)
    parts = (
        TextPart(text),
        TextPart("Before:"),
        ImagePart(before_png),
        TextPart("After:"),
        ImagePart(after_png),
    )
    return VLMRequest((Message("user", parts),), "check")


def reask_request(request: VLMRequest, reply_text: str, error: ReplyError) -> VLMRequest:
    """``request`` followed by the failed reply and a message naming what to correct."""
    return request.with_messages(
        Message("assistant", (TextPart(reply_text),)),
        Message("user", (TextPart(reask_message(error)),)),
    )
