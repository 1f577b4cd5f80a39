"""Demonstration datasets in the LeRobot layout (format v3.0): parquet tables written with
pyarrow, MP4 videos with PyAV; an episode enters the dataset atomically and, by default, only
when it succeeded. Needs the ``dataset`` extra (``pyarrow``, ``av``)."""

from moka_rt.dataset.actions import action_vector, twist_toward
from moka_rt.dataset.errors import (
    DatasetError,
    DatasetFormatError,
    EpisodeError,
    MissingDependencyError,
)
from moka_rt.dataset.features import ACTION_NAMES, DEFAULT_CAMERAS, STATE_NAMES, state_vector
from moka_rt.dataset.layout import CODEBASE_VERSION, DatasetSpec
from moka_rt.dataset.reader import DatasetReader, Episode, EpisodeMeta
from moka_rt.dataset.video import VideoSettings
from moka_rt.dataset.writer import DatasetWriter, EpisodeBuffer, EpisodeSummary

__all__ = [
    "ACTION_NAMES",
    "CODEBASE_VERSION",
    "DEFAULT_CAMERAS",
    "STATE_NAMES",
    "DatasetError",
    "DatasetFormatError",
    "DatasetReader",
    "DatasetSpec",
    "DatasetWriter",
    "Episode",
    "EpisodeBuffer",
    "EpisodeError",
    "EpisodeMeta",
    "EpisodeSummary",
    "MissingDependencyError",
    "VideoSettings",
    "action_vector",
    "state_vector",
    "twist_toward",
]
