"""Every wire message of MOKA-RT, as msgspec Structs encoded as msgpack.

This is the one schema file (DESIGN.md section 2). Streams carry ``stamp_ns`` (runtime clock) and
``seq``; images travel as raw bytes plus shape and dtype. Encoders and decoders are built once
(:func:`encode`, :func:`decoder_for`) and reused for every message.
"""

from __future__ import annotations

from functools import cache
from typing import Any, TypeVar

import msgspec
import numpy as np

T = TypeVar("T")


class Msg(msgspec.Struct, kw_only=True, omit_defaults=True):
    """Base of every wire message."""


# ---------------------------------------------------------------------------------------------
# Arrays and camera frames


class Array(Msg):
    """An n-d array as raw bytes; decode with :meth:`to_numpy`."""

    data: bytes
    shape: list[int]
    dtype: str

    @classmethod
    def from_numpy(cls, array: np.ndarray) -> Array:
        array = np.ascontiguousarray(array)
        return cls(data=array.tobytes(), shape=list(array.shape), dtype=array.dtype.str)

    def to_numpy(self) -> np.ndarray:
        return np.frombuffer(self.data, dtype=np.dtype(self.dtype)).reshape(self.shape)


class CameraFrame(Msg):
    """One RGB-D frame. Camera convention: OpenCV (x right, y down, z forward);
    ``extrinsics`` is the 4x4 camera-to-world pose, ``intrinsics`` the 3x3 K, depth in metres."""

    camera: str
    stamp_ns: int
    seq: int
    rgb: Array
    depth: Array
    intrinsics: list[list[float]]
    extrinsics: list[list[float]]
    masks: list[ObjectMask] = []
    """Only in a ``sim/capture`` reply: the masks of the request's ``segment`` names in this
    frame (never on the camera stream)."""


# ---------------------------------------------------------------------------------------------
# Robot state and command


class RobotState(Msg):
    """Proprioception of the arm, published by the sim (or a robot driver)."""

    stamp_ns: int
    seq: int
    joint_positions: list[float]
    joint_velocities: list[float]
    ee_position: list[float]
    """Fingertip centre, world frame, metres."""
    ee_quaternion: list[float]
    """Gripper orientation, world frame, (w, x, y, z)."""
    gripper_width: float
    holding: bool = False
    """True while the command watchdog holds the arm still."""


class RobotCommand(Msg):
    """End-effector command, latest-wins: ``mode`` is ``pose``, ``twist`` or ``joints``.

    ``mode == "pose"``: go to ``position`` / ``quaternion`` (w, x, y, z) of the fingertip centre.
    ``mode == "twist"``: move with ``linear`` (m/s) and ``angular`` (rad/s) in the world frame.
    ``gripper`` is the commanded opening in metres. The robot side holds still when the newest
    command is older than its watchdog timeout.
    """

    stamp_ns: int
    seq: int
    mode: str = "pose"
    position: list[float] = []
    quaternion: list[float] = []
    linear: list[float] = []
    angular: list[float] = []
    joints: list[float] = []
    """``mode == "joints"``: joint position targets (the neutral pose, for instance)."""
    gripper: float = 0.08


# ---------------------------------------------------------------------------------------------
# The simulator's requests (``<ns>/rpc/sim/...``)


class CaptureRequest(Msg):
    camera: str = "top"
    publish: bool = True
    """Also publish the frame on ``<ns>/camera/<camera>/rgbd``."""
    segmentation: bool = False
    """Also render the segmentation of this frame and keep it for ``sim/segment`` with the
    frame's ``seq`` (the last few such frames are kept)."""
    segment: list[str] = []
    """Segment these names in this frame too (implies ``segmentation``), in the same render
    job: the reply's ``masks`` holds one per name when every name is visible, none otherwise
    (``sim/segment`` with the frame's ``seq`` then says which is not)."""


class SegmentRequest(Msg):
    names: list[str]
    camera: str = "top"
    frame_seq: int = -1
    """Segment the captured frame with this ``seq`` (captured with ``segmentation``), so the
    masks are of exactly that image; -1: render the segmentation now."""


class ObjectMask(Msg):
    """A boolean mask (``mask``: uint8 0/1 H x W) of one named object, and its pixel box
    (``x0, y0, x1, y1``, ends exclusive)."""

    name: str
    mask: Array
    box: list[int]
    score: float = 1.0


class SegmentReply(Msg):
    masks: list[ObjectMask]


class ResetRequest(Msg):
    task: str = ""
    """"" keeps the current task."""
    seed: int = -1
    """-1 keeps the current seed."""


class TaskInfo(Msg):
    task: str
    seed: int
    instruction: str
    subtasks: list[PlannedSubtask]
    objects: list[str]
    aliases: dict[str, list[str]] = {}


class ObjectState(Msg):
    name: str
    position: list[float]
    quaternion: list[float]


class Truth(Msg):
    """Privileged simulator state: object poses and named part positions."""

    stamp_ns: int
    task: str
    seed: int
    objects: list[ObjectState]
    parts: dict[str, list[float]]


class SubtaskIndex(Msg):
    index: int


class CheckReply(Msg):
    index: int
    success: bool


class GroundTruth(Msg):
    """The affordance a perfect reply would give for a subtask (world metres); [] = none."""

    index: int
    grasp: list[float] = []
    function: list[float] = []
    target: list[float] = []
    pre_contact: list[float] = []
    post_contact: list[float] = []
    target_angle: str = "forward"
    grasp_yaw: float | None = None
    release: bool = True
    parts: dict[str, str] = {}
    target_region: list[float] = []
    """``[x, y, yaw, half_x, half_y]``: a container's floor where any target is as good."""


# ---------------------------------------------------------------------------------------------
# Marks drawn on the image, plans and motion replies


class Mark(Msg):
    """A labelled candidate keypoint drawn on the image (``P1`` red on the grasped object,
    ``Q1`` blue on the unattached object)."""

    label: str
    x: int
    y: int
    object: str


class Tile(Msg):
    """A waypoint-grid tile: chess-style ``name`` (columns a.. left to right, rows 1.. bottom to
    top) and its pixel box, ``x1``/``y1`` exclusive."""

    name: str
    x0: int
    y0: int
    x1: int
    y1: int


class MarkSet(Msg):
    """What was drawn on an annotated image: the metadata that travels with it."""

    width: int
    height: int
    marks: list[Mark]
    grid_rows: int
    grid_cols: int
    tiles: list[Tile]


class PlannedSubtask(Msg):
    """One entry of the high-level plan."""

    instruction: str
    object_grasped: str = ""
    object_unattached: str = ""
    motion_direction: str = ""


class MotionReply(Msg):
    """A validated low-level reply: labels refer to :class:`Mark` labels, tiles to
    :class:`Tile` names; "" where a field does not apply."""

    grasp_keypoint: str = ""
    function_keypoint: str = ""
    target_keypoint: str = ""
    pre_contact_tile: str = ""
    post_contact_tile: str = ""
    pre_contact_height: str = "same"
    post_contact_height: str = "same"
    target_angle: str = "forward"


# ---------------------------------------------------------------------------------------------
# Reasoning (``<ns>/rpc/reasoning/plan`` and ``motion``, both goals)


class PlanRequest(Msg):
    """High-level reasoning: split ``instruction`` into subtasks, looking at ``image_png``."""

    instruction: str
    image_png: bytes


class PlanAnswer(Msg):
    """The validated plan, or ``error`` (a reasoning failure) after the bounded re-asks."""

    subtasks: list[PlannedSubtask]
    text: str
    """The VLM's last reply, verbatim."""
    attempts: int
    backend: str
    model: str
    latency_s: float
    """Time spent waiting for the VLM."""
    error: str = ""


class MotionQuery(Msg):
    """Low-level reasoning for subtask ``subtask_index`` on its annotated image."""

    subtask_index: int
    subtask: PlannedSubtask
    annotated_png: bytes
    markset: MarkSet
    intrinsics: list[list[float]]
    extrinsics: list[list[float]]
    table_z: float = 0.0
    task: str = ""
    seed: int = -1
    """The episode's task and seed: in-context examples never come from this seed."""
    ground_truth: GroundTruth | None = None
    """Simulation only: the ground truth as of the annotated image (for a frame taken earlier,
    e.g. before a held tool was grasped); the oracle asks the sim when it is not given."""


class MotionAnswer(Msg):
    """The validated reply, or ``error`` (a reasoning failure) after the bounded re-asks."""

    reply: MotionReply | None
    text: str
    attempts: int
    backend: str
    model: str
    latency_s: float
    error: str = ""


class SingleQuery(Msg):
    """The no-hierarchy ablation: plan and every subtask's motion in one query, on an image
    with every object's marks."""

    instruction: str
    annotated_png: bytes
    markset: MarkSet
    intrinsics: list[list[float]]
    extrinsics: list[list[float]]
    table_z: float = 0.0
    ground_truths: list[GroundTruth] = []
    """Simulation only: each subtask's ground truth as of the image (the oracle asks the sim
    when they are not given)."""


class SingleStep(Msg):
    subtask: PlannedSubtask
    reply: MotionReply


class SingleAnswer(Msg):
    """The validated steps, or ``error`` (a reasoning failure) after the bounded re-asks."""

    steps: list[SingleStep]
    text: str
    attempts: int
    backend: str
    model: str
    latency_s: float
    error: str = ""


class CheckQuery(Msg):
    """A VLM yes/no success check of subtask ``subtask_index`` on before/after images."""

    subtask_index: int
    instruction: str
    before_png: bytes
    after_png: bytes


class CheckAnswer(Msg):
    success: bool
    reason: str
    text: str
    attempts: int
    backend: str
    model: str
    latency_s: float
    error: str = ""


# ---------------------------------------------------------------------------------------------
# Perception (``<ns>/rpc/perception/marks``)


class MarksRequest(Msg):
    """Mark a subtask's objects on a fresh frame of ``camera``; or, when ``objects`` is given
    (the no-hierarchy single query), every one of those that is visible, ``P``, ``Q``, ``R``..."""

    object_grasped: str = ""
    object_unattached: str = ""
    camera: str = "top"
    objects: list[str] = []
    frame_rgb: bool = True
    """Send the frame's RGB back in ``frame.rgb``; false leaves it empty (0 x 0 x 3) for a
    caller that does not need it (the annotated PNG holds the image with the marks)."""


class MarksReply(Msg):
    """The annotated image (PNG), what was drawn, each object's mask, and the frame used."""

    annotated_png: bytes
    markset: MarkSet
    masks: list[ObjectMask]
    frame: CameraFrame
    timings: dict[str, float] = {}
    """Seconds spent on ``frame`` (the capture), ``segment`` and ``annotate`` (keypoints, drawing,
    PNG) inside the perception actor."""


# ---------------------------------------------------------------------------------------------
# Grasping (``<ns>/rpc/grasping/propose``)


class GraspRequest(Msg):
    """Sample grasps of the object in ``box`` of a depth image, and pick the one nearest
    ``keypoint`` (world, [] = no selection) within ``max_distance`` metres."""

    depth: Array
    intrinsics: list[list[float]]
    extrinsics: list[list[float]]
    box: list[int]
    mask: Array | None = None
    keypoint: list[float] = []
    max_distance: float = 0.05
    seed: int = 0


class GraspCandidate(Msg):
    """A top-down grasp: fingertip centre (world), yaw about z, width between the contacts."""

    position: list[float]
    yaw: float
    width: float
    score: float


class GraspReply(Msg):
    grasps: list[GraspCandidate]
    """Best first."""
    selected: int = -1
    """Index of the grasp nearest the keypoint, -1 when none is within ``max_distance``."""
    selection_error: str = ""


# ---------------------------------------------------------------------------------------------
# Control (``<ns>/rpc/controller/execute`` and ``neutral``, both goals)


class PathPoseMsg(Msg):
    """A pose of a motion path: fingertip position (world), yaw, gripper opening, phase."""

    position: list[float]
    yaw: float
    gripper: float
    phase: str
    settle_s: float = 0.0
    max_speed: float = 0.0
    """Fingertip speed cap (m/s) on the way to this pose; 0 = the controller's limits."""


class ExecuteRequest(Msg):
    path: list[PathPoseMsg]
    label: str = ""


class NeutralRequest(Msg):
    """Go to the neutral pose: first up to ``safe_z`` (world, m), then in joint space."""

    safe_z: float = 0.0
    gripper: float = -1.0
    """Gripper opening on the way; -1 keeps the current command."""


class MotionProgress(Msg):
    progress: float
    phase: str


class MotionResult(Msg):
    """How a motion ended: ``status`` is ``succeeded``, ``tracking_error``, ``stalled``,
    ``stale_state``, ``grasp_lost``, ``cancelled`` or ``planning_error``."""

    status: str
    reason: str = ""
    duration_s: float = 0.0


# ---------------------------------------------------------------------------------------------
# The episode (``<ns>/rpc/orchestrator/episode``, a goal)


class EpisodeRequest(Msg):
    """Run one MOKA episode: reset the sim to ``task``/``seed`` ("" / -1 keep them)."""

    task: str = ""
    seed: int = -1
    instruction: str = ""
    output_dir: str = ""


class EpisodeProgress(Msg):
    subtask: int
    attempt: int
    stage: str


class EpisodeResult(Msg):
    success: bool
    folder: str
    record_json: bytes
    """The episode's ``episode.json``."""


# ---------------------------------------------------------------------------------------------
# Runtime: clock, events, metrics, calls, goals, actor info


class ClockTick(Msg):
    """Runtime time published on ``<ns>/clock`` by the time source (the sim in lockstep)."""

    stamp_ns: int
    seq: int
    period_ns: int = 0


class Event(Msg):
    """A structured log event or episode progress on ``<ns>/events/<actor>``."""

    stamp_ns: int
    actor: str
    level: str
    kind: str
    message: str
    data: dict[str, Any] = {}


class Metrics(Msg):
    """Periodic figures of one actor on ``<ns>/metrics/<actor>``."""

    stamp_ns: int
    actor: str
    values: dict[str, float]


class RpcError(Msg):
    """The body of an error reply: the exception's type name and message."""

    type: str
    message: str


class GoalRequest(Msg):
    """Starts a long action; ``payload`` is the method's own request, encoded."""

    goal_id: str
    payload: bytes


class GoalAccepted(Msg):
    goal_id: str


class GoalCancel(Msg):
    goal_id: str


class GoalUpdate(Msg):
    """Progress or the end of a goal on ``<ns>/goal/<actor>/<goal_id>``.

    ``status`` is ``progress`` while running, then one of ``succeeded`` (payload = result),
    ``failed`` (message = reason), ``cancelled``."""

    goal_id: str
    seq: int
    status: str
    payload: bytes = b""
    message: str = ""


class ActorInfo(Msg):
    """What ``<ns>/rpc/<actor>/_info`` answers: used by ``moka-rt ls``."""

    name: str
    group: str
    host: str
    pid: int
    cls: str
    started_ns: int
    methods: list[str] = []


class Empty(Msg):
    """A request or reply with no content."""


# ---------------------------------------------------------------------------------------------
# Encoding


def _encode_extra(value: Any) -> Any:
    """numpy scalars and arrays in list fields encode as plain numbers and lists."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise NotImplementedError(f"cannot encode {type(value).__name__} in a message")


_encoder = msgspec.msgpack.Encoder(enc_hook=_encode_extra)


def encode(message: Any) -> bytes:
    """Encode a message as msgpack bytes with the shared encoder."""
    return _encoder.encode(message)


@cache
def decoder_for(message_type: type[T]) -> msgspec.msgpack.Decoder[T]:
    """The one decoder for ``message_type``, created on first use and reused after."""
    return msgspec.msgpack.Decoder(message_type)


def decode(data: bytes | memoryview, message_type: type[T]) -> T:
    """Decode msgpack bytes as ``message_type``; raises ``msgspec.DecodeError`` or
    ``msgspec.ValidationError`` on bad input."""
    return decoder_for(message_type).decode(data)
