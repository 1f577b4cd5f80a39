"""The LeRobot dataset layout, format v3.0 (what ``lerobot`` 0.4 and later read):

```
meta/info.json                                   fps, features, totals, path templates
meta/stats.json                                  per-feature min/max/mean/std/count
meta/tasks.parquet                               task text (pandas index) -> task_index
meta/episodes/chunk-000/file-000.parquet         one row per episode: length, tasks, where its
                                                 rows and video frames are, its stats
data/chunk-000/file-000.parquet                  one row per frame
videos/observation.images.top/chunk-000/file-000.mp4
```

This writer puts one episode in each data, video and episode-metadata file (file index = the
episode's index within its chunk of ``CHUNK_SIZE``), which the format allows and which makes
every episode's commit a few renames.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from moka_rt.dataset.features import (
    ACTION_NAMES,
    DEFAULT_CAMERAS,
    STATE_NAMES,
    image_key,
)
from moka_rt.dataset.video import VideoSettings

CODEBASE_VERSION = "v3.0"
CHUNK_SIZE = 1000
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 500
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
EPISODES_DIR = "meta/episodes"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = EPISODES_DIR + "/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
SUBTASK_KEY = "subtask_index"
DEFAULT_FEATURES: dict[str, dict[str, Any]] = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}


def chunk_and_file(episode_index: int) -> tuple[int, int]:
    """The (chunk, file) indices of an episode's files."""
    return divmod(episode_index, CHUNK_SIZE)


@dataclass(frozen=True)
class DatasetSpec:
    """What a dataset holds: its rate, cameras, frame size, vector features, video encoding."""

    fps: int = 5
    """Frames per second: the control rate (5 Hz)."""
    cameras: tuple[str, ...] = DEFAULT_CAMERAS
    width: int = 320
    height: int = 240
    robot_type: str = "panda"
    state_names: tuple[str, ...] = STATE_NAMES
    action_names: tuple[str, ...] = ACTION_NAMES
    video: VideoSettings = field(default_factory=VideoSettings)

    def __post_init__(self) -> None:
        if self.fps <= 0:
            raise ValueError(f"fps must be a positive integer, got {self.fps}")
        if not self.cameras:
            raise ValueError("a dataset needs at least one camera")
        if self.width % 2 or self.height % 2 or self.width <= 0 or self.height <= 0:
            raise ValueError(
                f"frame size must be positive and even, got {self.width}x{self.height}"
            )

    @property
    def video_keys(self) -> tuple[str, ...]:
        return tuple(image_key(c) for c in self.cameras)

    def features(self) -> dict[str, dict[str, Any]]:
        """The ``features`` table of ``meta/info.json``."""
        out: dict[str, dict[str, Any]] = {}
        for key in self.video_keys:
            out[key] = {
                "dtype": "video",
                "shape": [self.height, self.width, 3],
                "names": ["height", "width", "channels"],
                "info": {
                    "video.height": self.height,
                    "video.width": self.width,
                    "video.codec": self.video.codec_name,
                    "video.pix_fmt": self.video.pix_fmt,
                    "video.is_depth_map": False,
                    "video.fps": self.fps,
                    "video.channels": 3,
                    "has_audio": False,
                },
            }
        out["observation.state"] = _vector("float32", self.state_names)
        out["action"] = _vector("float32", self.action_names)
        out[SUBTASK_KEY] = {"dtype": "int64", "shape": [1], "names": None}
        out.update({k: dict(v) for k, v in DEFAULT_FEATURES.items()})
        return out

    def info(self, total_episodes: int, total_frames: int, total_tasks: int) -> dict[str, Any]:
        """The whole ``meta/info.json``."""
        return {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": self.robot_type,
            "total_episodes": total_episodes,
            "total_frames": total_frames,
            "total_tasks": total_tasks,
            "chunks_size": CHUNK_SIZE,
            "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
            "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
            "fps": self.fps,
            "splits": {"train": f"0:{total_episodes}"},
            "data_path": DATA_PATH,
            "video_path": VIDEO_PATH,
            "features": self.features(),
        }


def _vector(dtype: str, names: Sequence[str]) -> dict[str, Any]:
    return {"dtype": dtype, "shape": [len(names)], "names": list(names)}


def spec_from_info(info: dict[str, Any], source: str) -> DatasetSpec:
    """Read back the :class:`DatasetSpec` of an existing ``meta/info.json``."""
    from moka_rt.dataset.errors import DatasetFormatError

    version = info.get("codebase_version")
    if version != CODEBASE_VERSION:
        raise DatasetFormatError(
            f"{source}: codebase_version is {version!r}; this reader handles {CODEBASE_VERSION!r}"
        )
    features = info.get("features", {})
    videos = [k for k, v in features.items() if v.get("dtype") == "video"]
    missing = [k for k in ("observation.state", "action") if k not in features]
    if missing or not videos:
        raise DatasetFormatError(
            f"{source}: features {', '.join(sorted(features))} lack "
            f"{', '.join(missing) or 'any video feature'}"
        )
    first = features[videos[0]]
    height, width = first["shape"][0], first["shape"][1]
    codec = {"h264": "libx264", "av1": "libsvtav1", "vp9": "libvpx-vp9"}.get(
        first.get("info", {}).get("video.codec", "h264"), "libx264"
    )
    return DatasetSpec(
        fps=int(info["fps"]),
        cameras=tuple(k.removeprefix("observation.images.") for k in videos),
        width=int(width),
        height=int(height),
        robot_type=info.get("robot_type") or "",
        state_names=tuple(features["observation.state"]["names"]),
        action_names=tuple(features["action"]["names"]),
        video=VideoSettings(codec=codec),
    )
