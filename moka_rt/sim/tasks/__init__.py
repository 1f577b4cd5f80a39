"""The evaluation task scenes of TASKS.md, by name."""

from __future__ import annotations

from moka_rt.sim.tasks.base import Task
from moka_rt.sim.tasks.drawer_closing import DrawerClosing
from moka_rt.sim.tasks.flower_arrangement import FlowerArrangement
from moka_rt.sim.tasks.fur_removing import FurRemoving
from moka_rt.sim.tasks.gift_preparation import GiftPreparation
from moka_rt.sim.tasks.laptop_packing import LaptopPacking
from moka_rt.sim.tasks.scene_task import TaskError
from moka_rt.sim.tasks.scissor_handing import ScissorHanding
from moka_rt.sim.tasks.table_wiping import TableWiping
from moka_rt.sim.tasks.watch_cleaning import WatchCleaning

TASKS: dict[str, type[Task]] = {
    cls.name: cls
    for cls in (
        TableWiping,
        WatchCleaning,
        GiftPreparation,
        LaptopPacking,
        FurRemoving,
        DrawerClosing,
        ScissorHanding,
        FlowerArrangement,
    )
}
"""Task name -> task class, in TASKS.md's order."""


class UnknownTaskNameError(TaskError, KeyError):
    """A task name that is not in :data:`TASKS`."""


def get_task(name: str) -> type[Task]:
    """The task class called ``name``; raises :class:`UnknownTaskNameError` listing the names."""
    try:
        return TASKS[name]
    except KeyError:
        raise UnknownTaskNameError(f"task {name!r} not found; tasks: {', '.join(TASKS)}") from None


__all__ = ["TASKS", "Task", "UnknownTaskNameError", "get_task"]
