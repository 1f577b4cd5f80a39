"""Requests of the ``policy`` actor (``<ns>/rpc/policy/start``, ``stop``, ``status``), to move
into ``msgs.py``."""

from __future__ import annotations

import msgspec

from moka_rt.msgs import Msg


class PolicyStart(Msg):
    """Act on ``subtasks`` subtasks in order from ``subtask``, from the next control tick on.

    Without ``check_period_s`` the policy acts on the first one until ``policy/stop``. With it,
    the policy itself asks the sim's check of the current subtask every ``check_period_s`` of
    runtime, at a tick, while the world waits for the tick's command; it goes on to the next
    subtask at the tick the check holds, and ends a subtask as failed at its time limit or when
    the arm stays still. Every decision falls on a tick, so a lockstep run is reproducible.
    """

    instruction: str
    subtask: int = 0
    """Index of the (first) subtask the policy acts on (the student is conditioned on it)."""
    subtasks: int = 1
    """How many subtasks to act on, ``subtask`` included (used with ``check_period_s``)."""
    check_period_s: float = 0.0
    """Runtime seconds between the sim's success checks of the current subtask (rounded to
    whole ticks, at least one); 0: no checks, act until stopped."""
    time_limit_s: float = 0.0
    """Runtime seconds a checked subtask may take at most (0: none); the checkpoint's
    demonstrations can make it shorter (see ``PolicyActorConfig.demonstration_factor``)."""
    reset: bool = False
    """Reset the sim to ``task`` and ``seed`` at the first tick, before acting: the episode
    then starts on a tick boundary from the seed's initial state, whatever the world did
    before (a previous episode, a reset between two ticks, idle ticks)."""
    task: str = ""
    seed: int = -1


class PolicySubtaskResult(Msg):
    """How a checked subtask ended."""

    index: int
    success: bool
    ticks: int
    """Control ticks the policy acted on it."""
    runtime_s: float
    reason: str = ""
    """Why it failed: the time limit, the arm standing still, a failed sim call."""


class PolicyStatus(Msg):
    running: bool
    instruction: str = ""
    ticks: int = 0
    """Control ticks the policy has acted on since it was last started."""
    mean_inference_ms: float = 0.0
    subtask: int = 0
    results: list[PolicySubtaskResult] = msgspec.field(default_factory=list)
    """The checked subtasks that ended since the last start, in order."""
    capture_failures: int = 0
    """Ticks since the last start that went without camera frames (the arm held)."""
