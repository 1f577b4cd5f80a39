"""Errors of the student policy package: one base class, specific subclasses."""

from __future__ import annotations


class PolicyError(Exception):
    """Base of every policy error."""


class CheckpointError(PolicyError):
    """A checkpoint file is missing, unreadable, or not a MOKA-RT student policy."""


class PolicyInputError(PolicyError):
    """Images, state or dataset do not match what the policy was built for."""
