"""Requests of the ``recorder`` actor (``<ns>/rpc/recorder/...``), to move into ``msgs.py``.

The orchestrator brackets each episode: ``begin`` when the task is reset, ``subtask`` when a
subtask starts, ``end`` with the episode's outcome. The recorder acknowledges every sampled
control tick on ``<ns>/recorder/sampled`` (a :class:`moka_rt.msgs.ClockTick` stamped with the
tick), so a lockstep time source can wait for it before advancing the world.
"""

from __future__ import annotations

from moka_rt.msgs import Msg


class BeginEpisode(Msg):
    task: str
    """The simulated task's name (``drawer_closing``)."""
    instruction: str
    """The free-form instruction: the dataset's task text."""
    seed: int = -1


class SubtaskStart(Msg):
    index: int
    instruction: str = ""


class EndEpisode(Msg):
    success: bool


class RecorderStatus(Msg):
    """What the recorder is doing, and (after ``end``) what became of the episode."""

    recording: bool
    frames: int = 0
    episodes: int = 0
    """Episodes in the dataset."""
    kept: bool = False
    episode_index: int = -1
    reason: str = ""
