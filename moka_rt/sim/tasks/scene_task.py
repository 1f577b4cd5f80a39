"""Shared machinery of the task scenes: table layout, bookkeeping of objects, distractors."""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

import mujoco
import numpy as np

from moka_rt.sim.tasks import predicates
from moka_rt.sim.tasks.base import TableFrame, Task
from moka_rt.sim.tasks.distractors import add_distractors

TABLE_MARGIN = 0.03
"""Objects keep this far (m) inside the table frame's bounds."""


class TaskError(Exception):
    """Base of the errors raised by the task scenes."""


class TaskNotBuiltError(TaskError):
    """A task method that needs the scene was called before :meth:`Task.build`."""


class Layout:
    """Table coordinates: ``u`` forward (+x) and ``v`` left (+y) of the table frame's centre."""

    def __init__(self, table: TableFrame) -> None:
        self.table = table
        self.centre = np.array([(table.x_min + table.x_max) / 2, (table.y_min + table.y_max) / 2])

    def xy(self, u: float, v: float) -> np.ndarray:
        """The table point at (u, v) from the centre, kept inside the bounds' margin."""
        t = self.table
        x = np.clip(self.centre[0] + u, t.x_min + TABLE_MARGIN, t.x_max - TABLE_MARGIN)
        y = np.clip(self.centre[1] + v, t.y_min + TABLE_MARGIN, t.y_max - TABLE_MARGIN)
        return np.array([x, y])

    def at(self, u: float, v: float, dz: float = 0.0) -> np.ndarray:
        """The table-top point at (u, v), raised by ``dz``."""
        return np.array([*self.xy(u, v), self.table.top_z + dz])


class SceneTask(Task):
    """A :class:`Task` that keeps its table, layout, objects and object groups after ``build``."""

    distractor_slots: ClassVar[tuple[tuple[float, float], ...]] = ()
    """Free (u, v) table spots, in :class:`Layout` coordinates, for one or two distractors."""

    def __init__(self) -> None:
        self.objects: tuple[str, ...] = ()
        self.object_groups: dict[str, tuple[str, ...]] = {}
        self._table: TableFrame | None = None
        self._layout: Layout | None = None

    @property
    def table(self) -> TableFrame:
        """The table frame the scene was built on."""
        if self._table is None:
            raise TaskNotBuiltError(f"task {self.name!r}: build() must run before this call")
        return self._table

    @property
    def layout(self) -> Layout:
        """Table coordinates of the scene."""
        if self._layout is None:
            raise TaskNotBuiltError(f"task {self.name!r}: build() must run before this call")
        return self._layout

    def build(self, spec: mujoco.MjSpec, table: TableFrame, rng: np.random.Generator) -> None:
        self._table = table
        self._layout = Layout(table)
        self.reset_latches()
        names = self.build_scene(spec, rng)
        slots = [self.layout.xy(u, v) for u, v in self.distractor_slots]
        distractors = add_distractors(spec, rng, slots, table.top_z) if slots else ()
        self.objects = (*names, *distractors)

    def build_scene(self, spec: mujoco.MjSpec, rng: np.random.Generator) -> Sequence[str]:
        """Add the task's own objects; returns the names of the root bodies it added."""
        raise NotImplementedError

    def reset_latches(self) -> None:
        """Clear any event the task remembers across steps (a button pressed once)."""

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.reset_latches()

    def own_bodies(self, model: mujoco.MjModel) -> set[int]:
        """Body ids of the task's root objects (to tell them from the robot in contacts)."""
        return {model.body(n).id for n in self.objects}

    def held(self, model: mujoco.MjModel, data: mujoco.MjData, body: str, height: float) -> bool:
        """Whether ``body`` is at least ``height`` above the table and touching the robot."""
        return predicates.height_above(data, body, self.table) > height and (
            predicates.touching_robot(model, data, body, self.own_bodies(model))
        )
