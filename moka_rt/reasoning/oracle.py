"""The privileged simulation backend: answers MOKA's prompts from ground truth.

The oracle speaks :class:`~moka_rt.reasoning.vlm.base.VLMBackend` and replies with the text a
good VLM would write (a line of reasoning, then the JSON in a code fence), so the parser and the
validation run for real. It reads what it needs from an :class:`OracleContext`: the task's
subtasks for a plan; for a motion, the subtask's ground-truth affordance, the MarkSet that was
drawn and the top camera, to project world points to pixels and pick the nearest marks and the
tiles that contain the waypoints (both in the target's row or column when the motion runs along
the image's rows or columns, as a VLM names a sideways sweep). Errors can be injected per
field at set rates (wrong keypoint: another mark of the same object; wrong tile: one 2+ tiles
away; wrong order: two subtasks swapped), drawn from a generator seeded by ``oracle_seed`` and
the request's digest, so the same request always gets the same answer. Its replies name it:
backend ``oracle``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import string
import time
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import msgspec
import numpy as np

from moka_rt.msgs import CameraFrame, MarkSet, PlannedSubtask
from moka_rt.reasoning.oracle_errors import ErrorInjector
from moka_rt.reasoning.validation import MOTION_KEYS, PLAN_KEYS, labels_on, tile_names
from moka_rt.reasoning.vlm.base import (
    VLMConfigError,
    VLMError,
    VLMReply,
    VLMRequest,
    request_digest,
)
from moka_rt.reasoning.vlm.config import VLMConfig

if TYPE_CHECKING:
    from moka_rt.sim.tasks.base import GroundTruthAffordance, Subtask

log = logging.getLogger(__name__)

ORACLE_BACKEND = "oracle"
ORACLE_MODEL = "oracle-ground-truth"


class OracleError(VLMError):
    """The oracle cannot answer: its context is missing or does not fit the request."""


@dataclass(frozen=True)
class PinholeCamera:
    """A camera in the OpenCV convention: ``intrinsics`` K (3x3), ``extrinsics`` the 4x4
    camera-to-world pose."""

    intrinsics: np.ndarray
    extrinsics: np.ndarray

    @classmethod
    def from_frame(cls, frame: CameraFrame) -> PinholeCamera:
        return cls(np.asarray(frame.intrinsics, float), np.asarray(frame.extrinsics, float))

    def project(self, point: np.ndarray) -> tuple[float, float]:
        """Pixel (u, v) of a world point; OracleError when it lies behind the camera."""
        rotation, origin = self.extrinsics[:3, :3], self.extrinsics[:3, 3]
        in_camera = rotation.T @ (np.asarray(point, float) - origin)
        if in_camera[2] <= 1e-9:
            raise OracleError(f"world point {np.round(point, 3).tolist()} is behind the camera")
        u, v, w = self.intrinsics @ in_camera
        return float(u / w), float(v / w)


@dataclass(frozen=True)
class OracleContext:
    """The ground truth the oracle answers from; build it with one of the ``for_*`` helpers."""

    subtasks: tuple[Subtask, ...] = ()
    subtask: PlannedSubtask | None = None
    affordances: tuple[GroundTruthAffordance, ...] = ()
    markset: MarkSet | None = None
    camera: PinholeCamera | None = None
    table_z: float = 0.0
    success: bool | None = None

    @classmethod
    def for_plan(cls, subtasks: Sequence[Subtask]) -> OracleContext:
        return cls(subtasks=tuple(subtasks))

    @classmethod
    def for_motion(
        cls,
        subtask: PlannedSubtask,
        affordance: GroundTruthAffordance,
        markset: MarkSet,
        camera: PinholeCamera,
        table_z: float,
    ) -> OracleContext:
        return cls(
            subtask=subtask,
            affordances=(affordance,),
            markset=markset,
            camera=camera,
            table_z=table_z,
        )

    @classmethod
    def for_single(
        cls,
        subtasks: Sequence[Subtask],
        affordances: Sequence[GroundTruthAffordance],
        markset: MarkSet,
        camera: PinholeCamera,
        table_z: float,
    ) -> OracleContext:
        return cls(
            subtasks=tuple(subtasks),
            affordances=tuple(affordances),
            markset=markset,
            camera=camera,
            table_z=table_z,
        )

    @classmethod
    def for_check(cls, success: bool) -> OracleContext:
        return cls(success=success)


ContextProvider = Callable[[VLMRequest], Awaitable[OracleContext]]


def tile_at(markset: MarkSet, u: float, v: float) -> str:
    """The tile containing pixel (u, v), clamped to the grid."""
    u = min(max(u, 0.0), markset.width - 1e-6)
    v = min(max(v, 0.0), markset.height - 1e-6)
    for tile in markset.tiles:
        if tile.x0 <= u < tile.x1 and tile.y0 <= v < tile.y1:
            return tile.name
    column = min(int(u * markset.grid_cols / markset.width), markset.grid_cols - 1)
    row_from_top = min(int(v * markset.grid_rows / markset.height), markset.grid_rows - 1)
    return f"{string.ascii_lowercase[column]}{markset.grid_rows - row_from_top}"


STRAIGHT_SLOPE = float(np.tan(np.deg2rad(22.5)))
"""A waypoint motion this close to the image's rows (or columns) is straight along them."""


def _tile_cell(name: str) -> tuple[int, int]:
    """(column, row) of a chess-style tile name: ``c4`` -> (2, 4)."""
    return string.ascii_lowercase.index(name[0]), int(name[1:])


def _straight_tiles(
    markset: MarkSet,
    camera: PinholeCamera,
    truth: GroundTruthAffordance,
    anchor: np.ndarray | None,
    reference_z: float,
    pre: str,
    post: str,
) -> tuple[str, str]:
    """The pre- and post-contact tiles, in the anchor's row (column) when the ground-truth motion
    runs along the image's rows (columns).

    Lifting moves from one tile's centre toward the other's, so tiles read independently turn a
    sweep that runs near a row boundary into a diagonal one (b3 -> c4: 45 degrees off, and
    only 70 % as far along the sweep). A VLM asked for a sideways sweep names two tiles in one
    row, the row of what it sweeps; each tile moves by one row (column) at most.
    """
    if not pre or not post or pre == post or anchor is None:
        return pre, post
    if truth.pre_contact is None or truth.post_contact is None:
        return pre, post
    u0, v0 = camera.project(np.array([*truth.pre_contact[:2], reference_z]))
    u1, v1 = camera.project(np.array([*truth.post_contact[:2], reference_z]))
    du, dv = abs(u1 - u0), abs(v1 - v0)
    (pc, pr), (qc, qr) = _tile_cell(pre), _tile_cell(post)
    ac, ar = _tile_cell(tile_at(markset, *camera.project(anchor)))
    if dv <= STRAIGHT_SLOPE * du and abs(pr - ar) <= 1 and abs(qr - ar) <= 1:
        pr = qr = ar
    elif du <= STRAIGHT_SLOPE * dv and abs(pc - ac) <= 1 and abs(qc - ac) <= 1:
        pc = qc = ac
    letters = string.ascii_lowercase
    return f"{letters[pc]}{pr}", f"{letters[qc]}{qr}"


def _fenced(value: Any) -> str:
    return "```json\n" + json.dumps(value, indent=2) + "\n```"


def _question_key(request: VLMRequest) -> str:
    """The request's text alone: the same question asked again about a fresh image."""
    texts = [
        part.text for message in request.messages for part in message.parts if hasattr(part, "text")
    ]
    return hashlib.sha256("\x00".join(texts).encode()).hexdigest()


class OracleBackend:
    """Answers plan, motion, single-query and check requests from an :class:`OracleContext`
    (``request.context``, else ``context_provider(request)``)."""

    def __init__(
        self,
        config: VLMConfig | None = None,
        *,
        context_provider: ContextProvider | None = None,
        above_threshold_m: float = 0.04,
    ) -> None:
        self.config = config or VLMConfig()
        self.context_provider = context_provider
        self.above_threshold_m = above_threshold_m
        self._asked: dict[str, int] = {}

    async def complete(self, request: VLMRequest) -> VLMReply:
        start = time.monotonic()
        context = request.context
        if context is None and self.context_provider is not None:
            context = await self.context_provider(request)
        if not isinstance(context, OracleContext):
            raise VLMConfigError(
                f"the oracle needs an OracleContext for this {request.purpose} request: set "
                "VLMRequest.context, or give make_backend a context provider; got "
                f"{type(context).__name__}"
            )
        digest = request_digest(request)
        # Asking the same question again draws again (a VLM sampling at temperature > 0), so a
        # retry on an unchanged scene is not doomed to repeat an injected error.
        question = _question_key(request)
        repeat = self._asked.get(question, 0)
        self._asked[question] = repeat + 1
        rng = np.random.default_rng([self.config.oracle_seed, int(digest[:15], 16), repeat])
        first = self.config.oracle_inject_first
        rates = (
            self.config
            if first == 0 or repeat < first
            else msgspec.structs.replace(
                self.config,
                oracle_wrong_keypoint_rate=0.0,
                oracle_wrong_tile_rate=0.0,
                oracle_wrong_order_rate=0.0,
                oracle_error_rate=0.0,
            )
        )
        inject = ErrorInjector(rates, rng)
        answer = {
            "plan": self._plan,
            "motion": self._motion,
            "single": self._single,
            "check": self._check,
        }.get(request.purpose)
        if answer is None:
            raise OracleError(
                f"the oracle answers plan, motion, single and check requests; "
                f"got purpose {request.purpose!r}"
            )
        text = answer(context, inject)
        return VLMReply(text, time.monotonic() - start, 0, 0, ORACLE_MODEL, ORACLE_BACKEND)

    def _plan(self, context: OracleContext, inject: ErrorInjector) -> str:
        if not context.subtasks:
            raise OracleError("the oracle's plan context has no subtasks")
        steps = inject.order([{k: getattr(s, k) for k in PLAN_KEYS} for s in context.subtasks])
        summary = "; ".join(f"({i}) {s['instruction']}" for i, s in enumerate(steps, 1))
        return f"Oracle reasoning from the task's ground truth: {summary}\n\n{_fenced(steps)}"

    def _motion(self, context: OracleContext, inject: ErrorInjector) -> str:
        if context.subtask is None or len(context.affordances) != 1:
            raise OracleError("the oracle's motion context needs the subtask and one affordance")
        fields, why = self._motion_fields(
            context, context.subtask, context.affordances[0], inject, single=False
        )
        return f"Oracle reasoning from the simulator's ground truth: {why}\n\n{_fenced(fields)}"

    def _single(self, context: OracleContext, inject: ErrorInjector) -> str:
        if not context.subtasks or len(context.affordances) != len(context.subtasks):
            raise OracleError("the oracle's single-query context needs one affordance per subtask")
        entries, reasons = [], []
        for subtask, affordance in zip(context.subtasks, context.affordances, strict=True):
            planned = PlannedSubtask(**{k: getattr(subtask, k) for k in PLAN_KEYS})
            fields, why = self._motion_fields(context, planned, affordance, inject, single=True)
            entries.append({**{k: getattr(planned, k) for k in PLAN_KEYS}, **fields})
            reasons.append(f"{planned.instruction}: {why}")
        entries = inject.order(entries)
        return (
            "Oracle reasoning from the simulator's ground truth. "
            + " ".join(reasons)
            + ("\n\n" + _fenced(entries))
        )

    @staticmethod
    def _check(context: OracleContext, inject: ErrorInjector) -> str:
        if context.success is None:
            raise OracleError("the oracle's check context has no success verdict")
        verdict = {
            "success": context.success,
            "reason": "oracle: the simulator's success predicate "
            + ("holds" if context.success else "does not hold"),
        }
        return f"Oracle check from the simulator's predicate.\n\n{_fenced(verdict)}"

    def _motion_fields(
        self,
        context: OracleContext,
        subtask: PlannedSubtask,
        truth: GroundTruthAffordance,
        inject: ErrorInjector,
        *,
        single: bool,
    ) -> tuple[dict[str, str], str]:
        markset, camera = context.markset, context.camera
        if markset is None or camera is None:
            raise OracleError("the oracle's motion context needs the MarkSet and the camera")
        grasped, unattached = subtask.object_grasped, subtask.object_unattached
        on_p = labels_on(markset, grasped, None if single else "P")
        on_q = labels_on(markset, unattached, None if single else "Q")

        def nearest(point: np.ndarray | None, labels: list[str]) -> str:
            marks = [m for m in markset.marks if m.label in labels]
            if not marks:
                return ""
            if point is None:
                u = float(np.mean([m.x for m in marks]))
                v = float(np.mean([m.y for m in marks]))
            else:
                u, v = camera.project(point)
            return min(marks, key=lambda m: (m.x - u) ** 2 + (m.y - v) ** 2).label

        grasp = nearest(truth.grasp, on_p) if grasped else ""
        function = ""
        if grasped and unattached and truth.function is not None:
            function = nearest(truth.function, on_p)
        # No ground-truth target (pull the held plug out): no mark names one, and a VLM gives none.
        target = nearest(truth.target, on_q) if unattached and truth.target is not None else ""
        if target and truth.target_region and on_q:
            # Into a container: the mark inside it (an object's first mark is its centre, the
            # deepest point of what is seen of it), not a wall mark that is nearer the spot.
            target = on_q[0]
        # Lifting reads the tiles on the plane through its anchor: the target, else the point
        # that is moved (the function or grasp point), else the table.
        anchor = next(
            (p for p in (truth.target, truth.function, truth.grasp) if p is not None), None
        )
        reference_z = float(anchor[2]) if anchor is not None else context.table_z
        tiles = tile_names(markset)
        fields = {
            "grasp_keypoint": inject.keypoint(grasp, on_p),
            "function_keypoint": inject.keypoint(function, on_p),
            "target_keypoint": inject.keypoint(target, on_q),
        }
        read: dict[str, str] = {}
        for phase, point in (
            ("pre_contact", truth.pre_contact),
            ("post_contact", truth.post_contact),
        ):
            tile, height = "", "same"
            if point is not None:
                # The tile is read where the waypoint appears at the reference height, which is
                # where lifting the tile at that height puts it back.
                u, v = camera.project(np.array([point[0], point[1], reference_z]))
                tile = tile_at(markset, u, v)
                if point[2] - reference_z > self.above_threshold_m:
                    height = "above"
            read[phase] = tile
            fields[f"{phase}_height"] = height
        pre_tile, post_tile = _straight_tiles(
            markset, camera, truth, anchor, reference_z, read["pre_contact"], read["post_contact"]
        )
        fields["pre_contact_tile"] = inject.tile(pre_tile, tiles)
        fields["post_contact_tile"] = inject.tile(post_tile, tiles)
        fields = inject.one_error(
            fields,
            {"grasp_keypoint": on_p, "function_keypoint": on_p, "target_keypoint": on_q},
            tiles,
        )
        fields["target_angle"] = truth.target_angle
        why = (
            f"grasp the {grasped or 'nothing'} at {fields['grasp_keypoint'] or 'no mark'}, "
            f"work with {fields['function_keypoint'] or 'the fingertips'}, make contact at "
            f"{fields['target_keypoint'] or 'no mark'}, approach from "
            f"{fields['pre_contact_tile'] or 'nowhere'} ({fields['pre_contact_height']}) and "
            f"leave to {fields['post_contact_tile'] or 'nowhere'} "
            f"({fields['post_contact_height']}), pointing {fields['target_angle']}."
        )
        return {k: fields[k] for k in MOTION_KEYS}, why
