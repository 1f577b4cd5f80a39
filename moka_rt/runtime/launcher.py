"""``moka-rt run``: the router, one supervised OS process per local group, progress, shutdown.

The launcher opens the runtime's Zenoh router endpoint, starts each group that is not marked
``remote`` as ``python -m moka_rt.runtime.group``, waits for every actor's liveliness token
(remote groups are filled in by ``moka-rt attach``), restarts failed groups per their policy,
prints events as they happen, and ends when the job actor reports its result, on Ctrl-C or
SIGTERM, or when a group fails for good. Every process is gone when it returns.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import zenoh

from moka_rt import msgs
from moka_rt.runtime.bus import Bus, zenoh_config
from moka_rt.runtime.config import GroupConfig, LoadedConfig
from moka_rt.runtime.console import Console
from moka_rt.runtime.errors import UNDECODABLE, ConfigError
from moka_rt.runtime.group import PARENT_ENV
from moka_rt.runtime.keys import Keys
from moka_rt.runtime.security import (
    ROUTER_NAME,
    exposure_warnings,
    password_variable,
    session_settings,
)

STOP_GRACE_S = 8.0
EXIT_INTERRUPTED = 130


@dataclass
class GroupProcess:
    """One supervised group process."""

    name: str
    config: GroupConfig
    argv: list[str]
    env: dict[str, str]
    process: asyncio.subprocess.Process | None = None
    restarts: int = 0
    exit_codes: list[int] = field(default_factory=list)

    @property
    def pid(self) -> int | None:
        return self.process.pid if self.process else None

    async def start(self) -> None:
        self.process = await asyncio.create_subprocess_exec(
            *self.argv, env=self.env, start_new_session=True, stdin=asyncio.subprocess.DEVNULL
        )


class Launcher:
    """Runs a loaded config until its job ends or it is told to stop."""

    def __init__(self, loaded: LoadedConfig, *, console: Console | None = None) -> None:
        self.loaded = loaded
        self.keys = Keys(loaded.runtime.namespace)
        self.console = console or Console(min_level=loaded.runtime.log_level)
        self.groups: dict[str, GroupProcess] = {}
        self.alive: set[str] = set()
        self._stop = asyncio.Event()
        self._stopping = False
        self.interrupted = False
        self.job_ok: bool | None = None
        self.failure: str | None = None

    # -- control -------------------------------------------------------------------------------

    def request_stop(self, interrupted: bool = True) -> None:
        if interrupted and not self._stop.is_set():
            self.interrupted = True
            self.console.line("stopping (signal received)", level="warning")
        self._stop.set()

    def _fail(self, reason: str) -> None:
        if self.failure is None:
            self.failure = reason
            self.console.line(f"runtime failed: {reason}", level="error")
        self._stop.set()

    # -- run -----------------------------------------------------------------------------------

    async def run(self) -> int:
        loop = asyncio.get_running_loop()
        rt = self.loaded.runtime
        for warning in exposure_warnings(rt.listen, rt.connect, rt.security):
            self.console.line(warning, level="warning")
        try:
            security = self._router_security()
        except ConfigError as exc:
            self.console.line(f"{self.loaded.path}: {exc}", level="error")
            return 2
        router_conf = zenoh_config(
            mode="router",
            listen=rt.listen,
            connect=rt.connect,
            multicast_scouting=rt.multicast_scouting,
            lease_ms=rt.lease_ms,
            keep_alive=rt.keep_alive,
            extra=rt.zenoh,
            security=security,
        )
        try:
            bus = Bus.open(router_conf, loop)
        except zenoh.ZError as exc:
            self.console.line(
                f"cannot open the router on {', '.join(rt.listen)}: {exc}", level="error"
            )
            return 1
        subs = [
            bus.watch_liveliness(self.keys.alive(), self._on_liveliness),
            bus.subscribe_keyed(self.keys.events(), self._on_event),
        ]
        self.console.line(
            f"router listening on {', '.join(rt.listen)} "
            f"(namespace {rt.namespace!r}, clock {rt.clock})"
        )
        supervisors: list[asyncio.Task[None]] = []
        try:
            for name, group in self.loaded.groups.items():
                if group.remote:
                    continue
                proc = GroupProcess(name, group, self._argv(name), self._env(name, group))
                self.groups[name] = proc
                supervisors.append(asyncio.create_task(self._supervise(proc)))
            await self._wait_started()
            if not self._stop.is_set():
                timeout = rt.job_timeout_s or None
                try:
                    await asyncio.wait_for(self._stop.wait(), timeout)
                except TimeoutError:
                    self._fail(f"job {rt.job!r} did not finish within {rt.job_timeout_s:.0f} s")
        finally:
            self._stopping = True
            await self._stop_all()
            for task in supervisors:
                task.cancel()
            await asyncio.gather(*supervisors, return_exceptions=True)
            for sub in subs:
                with contextlib.suppress(zenoh.ZError):
                    sub.undeclare()
            bus.close()
        return self._exit_code()

    def _exit_code(self) -> int:
        if self.failure is not None:
            return 1
        if self.loaded.runtime.job:
            if self.job_ok is None:
                return EXIT_INTERRUPTED if self.interrupted else 1
            return 0 if self.job_ok else 1
        return 0

    def _router_security(self) -> dict[str, Any]:
        """The router's security settings, after checking that every local group will find
        the secrets it needs (so a missing password stops the launch, not one group)."""
        rt = self.loaded.runtime
        groups = self.loaded.group_actors()
        for name, group in self.loaded.groups.items():
            if not group.remote:
                session_settings(
                    rt.security,
                    role="group",
                    name=name,
                    namespace=rt.namespace,
                    groups=groups,
                    environ=self._env(name, group),
                )
        return session_settings(
            rt.security, role="router", name=ROUTER_NAME, namespace=rt.namespace, groups=groups
        )

    def _argv(self, group: str) -> list[str]:
        argv = [
            sys.executable,
            "-m",
            "moka_rt.runtime.group",
            str(self.loaded.path),
            "--group",
            group,
        ]
        for override in self.loaded.overrides:
            argv += ["--set", override]
        return argv

    def _env(self, name: str, group: GroupConfig) -> dict[str, str]:
        env = dict(os.environ)
        auth = self.loaded.runtime.security.auth
        if auth is not None:
            # A group's process gets its own password only, not the other groups'.
            own = password_variable(auth.password_env, name)
            for other in self.loaded.groups:
                variable = password_variable(auth.password_env, other)
                if variable != own:
                    env.pop(variable, None)
        env.update(group.env)
        env[PARENT_ENV] = str(os.getpid())
        cwd = os.getcwd()
        env["PYTHONPATH"] = os.pathsep.join(p for p in (cwd, env.get("PYTHONPATH", "")) if p)
        return env

    async def _wait_started(self) -> None:
        rt = self.loaded.runtime
        expected = set(self.loaded.actors)
        deadline = time.monotonic() + rt.startup_timeout_s
        remote = {n: g for n, g in self.loaded.groups.items() if g.remote}
        for name, group in remote.items():
            self.console.line(
                f"waiting for remote group {name!r} ({', '.join(group.actors)}): start it with "
                f"`moka-rt attach {self.loaded.path} --group {name} --connect <router endpoint>`"
            )
        while not self._stop.is_set():
            missing = expected - self.alive
            if not missing:
                self.console.line(f"all {len(expected)} actors running")
                return
            if time.monotonic() >= deadline:
                where = {a.name: a.group for a in self.loaded.actors.values()}
                self._fail(
                    "actors not running after "
                    f"{rt.startup_timeout_s:.0f} s: "
                    + ", ".join(f"{m} (group {where[m]})" for m in sorted(missing))
                )
                return
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._stop.wait(), 0.05)

    async def _supervise(self, proc: GroupProcess) -> None:
        while True:
            await proc.start()
            assert proc.process is not None
            code = await proc.process.wait()
            proc.exit_codes.append(code)
            if self._stopping:
                return
            if code == 0:
                self.console.line(f"group {proc.name!r} exited")
                if any(a == self.loaded.runtime.job for a in proc.config.actors):
                    self._fail(f"group {proc.name!r} of the job exited before the job ended")
                return
            reason = f"signal {-code}" if code < 0 else f"exit code {code}"
            if proc.config.restart == "on-failure" and proc.restarts < proc.config.max_restarts:
                delay = proc.config.backoff_s * (2**proc.restarts)
                proc.restarts += 1
                self.console.line(
                    f"group {proc.name!r} died ({reason}); restart {proc.restarts}/"
                    f"{proc.config.max_restarts} in {delay:.1f} s",
                    level="warning",
                )
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._stop.wait(), delay)
                if self._stopping or self._stop.is_set():
                    return
                continue
            self._fail(
                f"group {proc.name!r} died ({reason})"
                + (f" after {proc.restarts} restarts" if proc.restarts else "")
            )
            return

    async def _stop_all(self) -> None:
        procs = [
            p.process
            for p in self.groups.values()
            if p.process is not None and p.process.returncode is None
        ]
        for process in procs:
            with contextlib.suppress(ProcessLookupError):
                process.send_signal(signal.SIGTERM)
        if not procs:
            return
        waits = [asyncio.create_task(p.wait()) for p in procs]
        _, pending = await asyncio.wait(waits, timeout=STOP_GRACE_S)
        for process in procs:
            if process.returncode is None:
                self.console.line(
                    f"process {process.pid} ignored SIGTERM; killing it", level="warning"
                )
                with contextlib.suppress(ProcessLookupError):
                    process.kill()
        if pending:
            await asyncio.gather(*pending, return_exceptions=True)

    # -- bus callbacks (on the event loop) -----------------------------------------------------

    def _on_liveliness(self, key: str, alive: bool) -> None:
        actor = self.keys.actor_of_alive(key)
        if alive:
            self.alive.add(actor)
            self.console.line(f"+ {actor}", level="debug" if self._stopping else "info")
        else:
            self.alive.discard(actor)
            if not self._stopping:
                self.console.line(f"- {actor} (gone)", level="warning")

    def _on_event(self, _key: str, payload: bytes) -> None:
        try:
            event = msgs.decode(payload, msgs.Event)
        except UNDECODABLE:
            return
        self.console.event(event)
        if event.kind == "job_done" and event.actor == self.loaded.runtime.job:
            self.job_ok = bool(event.data.get("ok"))
            self.request_stop(interrupted=False)


async def launch(loaded: LoadedConfig, console: Console | None = None) -> int:
    launcher = Launcher(loaded, console=console)
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, launcher.request_stop)
    return await launcher.run()
