"""One process group: the actors of a config group in one OS process with one Zenoh session.

Started by ``moka-rt run`` for each local group (``python -m moka_rt.runtime.group``) and by
``moka-rt attach`` on another machine. It sets every actor up, declares their liveliness
tokens, runs them, publishes their metrics, and on SIGTERM/SIGINT (or a failed actor) runs every
actor's ``shutdown`` and exits: 0 after a requested stop, 1 after a failure.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import os
import signal
import sys
import time
from typing import Any

import zenoh

from moka_rt import msgs
from moka_rt.runtime.actor import Actor, JobResult
from moka_rt.runtime.bus import Bus, zenoh_config
from moka_rt.runtime.clock import Clock, LockstepClock, RealtimeClock
from moka_rt.runtime.config import GroupConfig, LoadedConfig, import_actor_class, load_config
from moka_rt.runtime.context import ActorContext
from moka_rt.runtime.errors import ConfigError
from moka_rt.runtime.keys import Keys
from moka_rt.runtime.security import session_settings

log = logging.getLogger("moka.group")

SHUTDOWN_TIMEOUT_S = 5.0
PARENT_ENV = "MOKA_RT_PARENT_PID"
METRICS_PERIOD_S = 1.0


def group_session_config(
    loaded: LoadedConfig,
    connect: list[str] | None = None,
    *,
    group: str = "",
    environ: dict[str, str] | None = None,
) -> zenoh.Config:
    """The session of ``group``'s process; with ``[runtime.security]`` it authenticates as
    the user ``group`` (password from the environment) or with the group's certificate."""
    rt = loaded.runtime
    security = session_settings(
        rt.security,
        role="group",
        name=group,
        namespace=rt.namespace,
        groups=loaded.group_actors(),
        environ=environ,
    )
    return zenoh_config(
        mode=rt.mode,
        listen=["tcp/127.0.0.1:0"] if rt.mode == "peer" else [],
        connect=connect if connect else rt.listen,
        multicast_scouting=rt.multicast_scouting,
        lease_ms=rt.lease_ms,
        keep_alive=rt.keep_alive,
        extra=rt.zenoh,
        security=security,
    )


def make_clock(loaded: LoadedConfig) -> Clock:
    return LockstepClock() if loaded.runtime.clock == "lockstep" else RealtimeClock()


class GroupHost:
    """Runs the actors of one group until stopped."""

    def __init__(self, loaded: LoadedConfig, group: str, connect: list[str] | None = None) -> None:
        if group not in loaded.groups:
            raise ConfigError(
                f"{loaded.path}: no group {group!r}; groups: {', '.join(loaded.groups)}"
            )
        self.loaded = loaded
        self.group = group
        self.connect = connect
        self.stop_requested = asyncio.Event()
        self.failed: str | None = None
        self.actors: list[Actor[Any]] = []
        self.contexts: list[ActorContext] = []

    def request_stop(self) -> None:
        self.stop_requested.set()

    async def run(self) -> int:
        loop = asyncio.get_running_loop()
        rt = self.loaded.runtime
        keys = Keys(rt.namespace)
        clock = make_clock(self.loaded)
        bus = Bus.open(group_session_config(self.loaded, self.connect, group=self.group), loop)
        tokens: list[zenoh.LivelinessToken] = []
        clock_sub = None
        if isinstance(clock, LockstepClock):
            clock_sub = bus.subscribe_keyed(keys.clock, lambda _k, p: _on_tick(clock, p))
        run_tasks: dict[asyncio.Task[Any], ActorContext] = {}
        try:
            for spec in self.loaded.actors_of(self.group):
                cls = import_actor_class(spec.class_path)
                ctx = ActorContext(
                    name=spec.name,
                    group=self.group,
                    bus=bus,
                    keys=keys,
                    clock=clock,
                    log_level=rt.log_level,
                    class_path=spec.class_path,
                )
                self.contexts.append(ctx)
                actor = cls(ctx, spec.config)
                self.actors.append(actor)
                ctx._ensure_queryable()
                await actor.setup()
            for ctx in self.contexts:
                tokens.append(bus.declare_token(keys.alive(ctx.name)))
            for actor, ctx in zip(self.actors, self.contexts, strict=True):
                task = asyncio.create_task(actor.run(), name=f"run-{ctx.name}")
                run_tasks[task] = ctx
            metrics = asyncio.create_task(self._publish_metrics())
            stop = asyncio.create_task(self.stop_requested.wait())
            pending = set(run_tasks)
            while pending and not self.stop_requested.is_set():
                done, pending = await asyncio.wait(
                    pending | {stop}, return_when=asyncio.FIRST_COMPLETED
                )
                pending.discard(stop)
                for task in done:
                    if task is stop:
                        continue
                    self._actor_finished(task, run_tasks[task], keys, bus)
                if self.failed:
                    break
            if not pending and not self.failed and not self.stop_requested.is_set():
                # Every actor returned: nothing left to do but wait for the stop.
                await self.stop_requested.wait()
            metrics.cancel()
            stop.cancel()
            for task in pending:
                task.cancel()
            await asyncio.gather(*pending, return_exceptions=True)
        except Exception as exc:
            self.failed = f"{type(exc).__name__}: {exc}"
            log.error("group %s failed: %s", self.group, self.failed, exc_info=exc)
        finally:
            await self._shutdown_all()
            for token in tokens:
                _quiet(token.undeclare)
            if clock_sub is not None:
                _quiet(clock_sub.undeclare)
            bus.close()
        return 1 if self.failed else 0

    def _actor_finished(
        self, task: asyncio.Task[Any], ctx: ActorContext, keys: Keys, bus: Bus
    ) -> None:
        if task.cancelled():
            return
        exc = task.exception()
        if exc is not None:
            self.failed = f"actor {ctx.name!r} failed: {type(exc).__name__}: {exc}"
            ctx.event("actor_failed", self.failed, level="error", error=str(exc))
            log.error("%s", self.failed, exc_info=exc)
            return
        result = task.result()
        if ctx.name == self.loaded.runtime.job:
            if not isinstance(result, JobResult):
                result = JobResult(
                    ok=False, summary=f"job actor {ctx.name!r} returned no JobResult"
                )
            ctx.event(
                "job_done",
                result.summary or ("job succeeded" if result.ok else "job failed"),
                level="info" if result.ok else "error",
                ok=result.ok,
                **result.data,
            )

    async def _publish_metrics(self) -> None:
        while True:
            await asyncio.sleep(METRICS_PERIOD_S)
            for ctx in self.contexts:
                ctx.publish_metrics()

    async def _shutdown_all(self) -> None:
        for actor, ctx in reversed(list(zip(self.actors, self.contexts, strict=False))):
            try:
                await asyncio.wait_for(actor.shutdown(), SHUTDOWN_TIMEOUT_S)
            except TimeoutError:
                log.error(
                    "actor %s: shutdown took longer than %.0f s", ctx.name, SHUTDOWN_TIMEOUT_S
                )
            except Exception as exc:
                log.error("actor %s: shutdown failed: %s", ctx.name, exc, exc_info=exc)
            await ctx.close()


def _on_tick(clock: LockstepClock, payload: bytes) -> None:
    try:
        tick = msgs.decode(payload, msgs.ClockTick)
    except Exception:  # a bad tick must never stop the clock of this process
        log.warning("dropped a clock tick that does not decode")
        return
    clock.advance(tick.stamp_ns)


def _quiet(fn: Any) -> None:
    with contextlib.suppress(zenoh.ZError):
        fn()


def setup_process_logging(level: str = "warning") -> None:
    """Console logging of a group process at ``level`` (its events go to the bus as well)."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setLevel(getattr(logging, level.upper()))
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    root.addHandler(handler)
    root.setLevel(min(root.level or logging.WARNING, handler.level))


async def host_group(loaded: LoadedConfig, group: str, connect: list[str] | None = None) -> int:
    host = GroupHost(loaded, group, connect)
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, host.request_stop)
    started = time.monotonic()
    code = await host.run()
    log.debug("group %s ran %.1f s", group, time.monotonic() - started)
    return code


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="moka-rt-group", description=__doc__)
    parser.add_argument("config")
    parser.add_argument("--group", required=True)
    parser.add_argument("--connect", action="append", default=[])
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--console-level", default="error")
    args = parser.parse_args(argv)
    setup_process_logging(args.console_level)
    try:
        loaded = load_config(args.config, args.overrides)
    except ConfigError as exc:
        print(f"moka-rt: {exc}", file=sys.stderr)
        return 2
    if os.environ.get(PARENT_ENV):
        _die_with_parent(int(os.environ[PARENT_ENV]))
    if args.group in loaded.groups:
        apply_scheduling(loaded.groups[args.group], args.group)
    try:
        return asyncio.run(host_group(loaded, args.group, args.connect or None))
    except ConfigError as exc:
        print(f"moka-rt: {exc}", file=sys.stderr)
        return 2


def apply_scheduling(group: GroupConfig, name: str) -> None:
    """Set the process's scheduling from its group config, before any thread starts (threads
    inherit it); without the privilege, warn and go on with the normal scheduler."""
    try:
        if group.nice:
            os.nice(group.nice)
        if group.realtime_priority:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(group.realtime_priority))
    except (PermissionError, OSError, AttributeError) as exc:
        log.warning(
            "group %s: could not set its scheduling (realtime_priority %d, nice %d): %s;"
            " running with the normal scheduler",
            name,
            group.realtime_priority,
            group.nice,
            exc,
        )


def _die_with_parent(parent_pid: int) -> None:
    """Ask Linux to SIGTERM this process if the launcher dies, so nothing is left behind."""
    if sys.platform == "linux":
        import ctypes

        try:
            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            pr_set_pdeathsig = 1
            libc.prctl(pr_set_pdeathsig, signal.SIGTERM)
        except OSError:
            log.debug("prctl unavailable; the group will not follow its parent's death")
    if os.getppid() != parent_pid:
        # The launcher died before prctl took effect.
        sys.exit(1)


if __name__ == "__main__":
    sys.exit(main())
