"""Errors of the simulated world; every message says what exists and what was asked for."""

from __future__ import annotations


class SimError(Exception):
    """Base of every error raised by :mod:`moka_rt.sim`."""


class UnknownTaskError(SimError):
    """A task name that is not in the registry."""


class UnknownCameraError(SimError):
    """A camera name that the scene does not have."""


class UnknownObjectError(SimError):
    """An object name (or alias) that is unknown or not visible from the camera."""


class RenderSizeError(SimError):
    """An image size larger than the offscreen buffer the world was built with."""
