"""The actor base class: a lifecycle (setup, run, shutdown), a typed config, a context."""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field
from typing import Any, ClassVar, Generic, TypeVar

import msgspec

from moka_rt.runtime.context import ActorContext


class NoConfig(msgspec.Struct, forbid_unknown_fields=True):
    """The config of an actor that takes none."""


C = TypeVar("C")


@dataclass
class JobResult:
    """What the job actor's ``run`` returns: decides the exit code of ``moka-rt run``."""

    ok: bool
    summary: str = ""
    data: dict[str, Any] = field(default_factory=dict)


class Actor(Generic[C]):
    """Base of every actor.

    Subclasses set ``Config`` to a msgspec Struct (``forbid_unknown_fields=True``) decoded from
    the actor's table of the runtime config, register their methods and subscriptions in
    :meth:`setup`, do their work in :meth:`run` (the default waits until shutdown) and release
    what they hold in :meth:`shutdown`, which always runs, also after a failed setup or run.
    Heavy imports belong in ``setup`` so that validating a config stays cheap.
    """

    Config: ClassVar[type[Any]] = NoConfig

    def __init__(self, ctx: ActorContext, config: C) -> None:
        self.ctx = ctx
        self.config = config

    @property
    def log(self):
        return self.ctx.log

    async def setup(self) -> None:
        """Prepare: serve methods, subscribe, load models. The liveliness token is declared
        once every actor of the process has finished setup."""

    async def run(self) -> JobResult | None:
        """The actor's main loop; the default idles until shutdown."""
        await asyncio.Event().wait()
        return None

    async def shutdown(self) -> None:
        """Release resources; leave the robot safe."""
