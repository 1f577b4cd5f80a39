"""Requests of the ``policy`` actor (``<ns>/rpc/policy/start``, ``stop``, ``status``), to move
into ``msgs.py``."""

from __future__ import annotations

from moka_rt.msgs import Msg


class PolicyStart(Msg):
    instruction: str
    subtask: int = 0
    """Index of the subtask the policy acts on (the student is conditioned on it)."""


class PolicyStatus(Msg):
    running: bool
    instruction: str = ""
    ticks: int = 0
    """Control ticks the policy has acted on since it was last started."""
    mean_inference_ms: float = 0.0
    subtask: int = 0
