"""Errors of the dataset package: one base class, specific subclasses."""

from __future__ import annotations


class DatasetError(Exception):
    """Base of every dataset error."""


class DatasetFormatError(DatasetError):
    """A dataset on disk is not the LeRobot layout this package writes, or is inconsistent."""


class EpisodeError(DatasetError):
    """A frame or an episode does not fit the dataset's features."""


class MissingDependencyError(DatasetError):
    """An optional package (``pyarrow``, ``av``) of the ``dataset`` extra is not installed."""
