"""Runtime configs: TOML files decoded into msgspec Structs, with errors that name the file, the
key path and what was expected, and ``--set key.path=value`` overrides validated the same way.

A config has a ``[runtime]`` table, a ``[groups.<name>]`` table per process group, and one table
per actor named in a group (``[sim]``, ``[reasoning.vlm]``, ...), decoded with that actor's
``Config`` Struct.
"""

from __future__ import annotations

import copy
import importlib
import os
import re
import sys
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import msgspec

from moka_rt.runtime.errors import ConfigError
from moka_rt.runtime.keys import Keys, check_name
from moka_rt.runtime.security import SecurityConfig, SecurityConfigError, validate_security

BUILTIN_ACTORS: dict[str, str] = {
    "sim": "actors.sim:SimActor",
    "perception": "actors.perception:PerceptionActor",
    "reasoning": "actors.reasoning:ReasoningActor",
    "grasping": "actors.grasping:GraspingActor",
    "controller": "actors.controller:ControllerActor",
    "orchestrator": "actors.orchestrator:OrchestratorActor",
    "recorder": "actors.recorder:RecorderActor",
    "policy": "actors.policy:PolicyActor",
}
"""Actor name -> ``module:Class`` of the built-in actors; a group's ``classes`` table adds more."""


class RuntimeConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The ``[runtime]`` table."""

    namespace: str = "moka"
    """Prefix of every key expression; parallel runtimes use different namespaces."""
    listen: list[str] = msgspec.field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    """Endpoints the router of ``moka-rt run`` listens on."""
    connect: list[str] = msgspec.field(default_factory=list)
    """Endpoints the router (and attached groups) connect to, e.g. another router."""
    mode: Literal["client", "peer"] = "client"
    """Zenoh mode of the group processes (they connect to the router)."""
    clock: Literal["realtime", "lockstep"] = "realtime"
    lease_ms: int = 3000
    """A frozen or cut-off peer is declared gone within this time (the Zenoh transport lease
    is set one keep-alive period shorter, since Zenoh notices an expiry up to that late)."""
    keep_alive: int = 4
    """Keep-alive messages per lease."""
    multicast_scouting: bool = False
    job: str = ""
    """Name of the actor whose result decides the exit code of ``moka-rt run`` ("" = none)."""
    job_timeout_s: float = 0.0
    """Give up on the job after this long (0 = no limit)."""
    startup_timeout_s: float = 30.0
    """How long ``run`` waits for every actor's liveliness token."""
    log_level: Literal["debug", "info", "warning", "error"] = "info"
    zenoh: dict[str, Any] = msgspec.field(default_factory=dict)
    """Extra Zenoh config (JSON5 paths -> values), applied after everything else."""
    security: SecurityConfig = msgspec.field(default_factory=SecurityConfig)
    """TLS, user/password and who may write the robot's keys (``[runtime.security]``)."""


class GroupConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """A ``[groups.<name>]`` table: actors that share one OS process."""

    actors: list[str]
    remote: bool = False
    """Started elsewhere with ``moka-rt attach``; ``run`` only waits for its actors."""
    restart: Literal["never", "on-failure"] = "never"
    max_restarts: int = 3
    backoff_s: float = 0.5
    """First restart delay; doubles on every restart."""
    classes: dict[str, str] = msgspec.field(default_factory=dict)
    """Actor name -> ``module:Class`` for actors that are not built in."""
    env: dict[str, str] = msgspec.field(default_factory=dict)
    """Extra environment variables of the group's process."""
    realtime_priority: int = 0
    """1-99: run the process under SCHED_FIFO at this priority (the controller's group, so
    that busy neighbours cannot delay its ticks); 0 = the normal scheduler."""
    nice: int = 0
    """Niceness change of the process (negative = more CPU share; needs privileges)."""


@dataclass(frozen=True)
class ActorSpec:
    """A resolved actor: where its class is, which group runs it, its decoded config."""

    name: str
    group: str
    class_path: str
    config: Any


@dataclass(frozen=True)
class LoadedConfig:
    """A validated config file plus its overrides."""

    path: Path
    overrides: tuple[str, ...]
    runtime: RuntimeConfig
    groups: dict[str, GroupConfig]
    actors: dict[str, ActorSpec] = field(default_factory=dict)

    def actors_of(self, group: str) -> list[ActorSpec]:
        return [self.actors[name] for name in self.groups[group].actors]

    def group_actors(self) -> dict[str, list[str]]:
        """Group name -> the names of its actors."""
        return {name: list(group.actors) for name, group in self.groups.items()}


def load_config(
    path: str | Path, overrides: typing.Sequence[str] = (), *, resolve_actors: bool = True
) -> LoadedConfig:
    """Read, override and validate a runtime config; raise :class:`ConfigError` on any fault."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the config: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (TOML must be): {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    for override in overrides:
        apply_override(raw, override, source=str(path))
    return validate_config(
        raw, source=str(path), path=path, overrides=tuple(overrides), resolve_actors=resolve_actors
    )


def validate_config(
    raw: dict[str, Any],
    *,
    source: str,
    path: Path | None = None,
    overrides: tuple[str, ...] = (),
    resolve_actors: bool = True,
) -> LoadedConfig:
    """Validate an already parsed config dict (see :func:`load_config`)."""
    runtime = _convert(raw.get("runtime", {}), RuntimeConfig, source, "runtime")
    try:
        Keys(runtime.namespace)
    except ValueError as exc:
        raise ConfigError(f"{source}: runtime.namespace: {exc}") from None
    groups_raw = raw.get("groups", {})
    if not isinstance(groups_raw, dict) or not groups_raw:
        raise ConfigError(f"{source}: [groups] must have at least one [groups.<name>] table")
    groups = {
        name: _convert(table, GroupConfig, source, f"groups.{name}")
        for name, table in groups_raw.items()
    }
    owner: dict[str, str] = {}
    for gname, group in groups.items():
        for actor in group.actors:
            try:
                check_name("actor", actor)
            except ValueError as exc:
                raise ConfigError(f"{source}: groups.{gname}.actors: {exc}") from None
            if actor in owner:
                raise ConfigError(
                    f"{source}: actor {actor!r} is in groups {owner[actor]!r} and {gname!r}; "
                    "an actor runs in exactly one group"
                )
            owner[actor] = gname
        for actor in group.classes:
            if actor not in group.actors:
                raise ConfigError(
                    f"{source}: groups.{gname}.classes.{actor}: {actor!r} is not in "
                    f"groups.{gname}.actors ({', '.join(group.actors)})"
                )
    for key in raw:
        if key not in ("runtime", "groups") and key not in owner:
            raise ConfigError(
                f"{source}: unknown top-level key {key!r}; expected 'runtime', 'groups' or the "
                f"table of an actor named in a group ({', '.join(sorted(owner)) or 'none'})"
            )
    if runtime.job and runtime.job not in owner:
        raise ConfigError(
            f"{source}: runtime.job: {runtime.job!r} is not an actor of any group "
            f"({', '.join(sorted(owner))})"
        )
    try:
        validate_security(runtime.security, {n: g.actors for n, g in groups.items()}, runtime.mode)
    except SecurityConfigError as exc:
        raise SecurityConfigError(f"{source}: {exc}") from None
    actors: dict[str, ActorSpec] = {}
    if resolve_actors:
        for actor, gname in owner.items():
            class_path = groups[gname].classes.get(actor) or BUILTIN_ACTORS.get(actor)
            if class_path is None:
                raise ConfigError(
                    f"{source}: actor {actor!r} of group {gname!r} is not built in "
                    f"({', '.join(BUILTIN_ACTORS)}); give its class in "
                    f'[groups.{gname}.classes] as {actor} = "module:Class"'
                )
            cls = import_actor_class(class_path, source=source, where=f"groups.{gname}")
            config = _convert(raw.get(actor, {}), cls.Config, source, actor)
            actors[actor] = ActorSpec(actor, gname, class_path, config)
    return LoadedConfig(path or Path(source), overrides, runtime, groups, actors)


def import_actor_class(class_path: str, *, source: str = "", where: str = "") -> type:
    """Import ``module:Class`` and check it is an Actor subclass."""
    from moka_rt.runtime.actor import Actor

    prefix = f"{source}: {where}: " if source else ""
    module_name, _, attr = class_path.partition(":")
    dotted = module_name.split(".")
    if not all(part.isidentifier() for part in dotted) or not attr.isidentifier():
        raise ConfigError(f"{prefix}actor class {class_path!r} must look like 'module:Class'")
    if os.getcwd() not in sys.path:
        # Like `python -m`: user actors in the working directory are importable.
        sys.path.insert(0, os.getcwd())
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ConfigError(
            f"{prefix}cannot import {module_name!r} for {class_path!r}: {exc}"
        ) from exc
    cls = getattr(module, attr, None)
    if not (isinstance(cls, type) and issubclass(cls, Actor)):
        raise ConfigError(f"{prefix}{class_path!r} is not an Actor subclass")
    return cls


_OVERRIDE = re.compile(r"^([A-Za-z0-9_\-]+(?:\.[A-Za-z0-9_\-]+)*)=(.*)$", re.S)


def apply_override(raw: dict[str, Any], override: str, *, source: str = "--set") -> None:
    """Apply ``key.path=value`` to a parsed config in place; the value is read as a TOML value
    (``3``, ``true``, ``"x"``, ``[1, 2]``) and else taken as a plain string."""
    match = _OVERRIDE.match(override.strip())
    if not match:
        raise ConfigError(f"--set {override!r}: expected key.path=value")
    dotted, text = match.groups()
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text
    parts = dotted.split(".")
    table = raw
    for i, part in enumerate(parts[:-1]):
        nxt = table.setdefault(part, {})
        if not isinstance(nxt, dict):
            where = ".".join(parts[: i + 1])
            raise ConfigError(f"--set {override!r}: {where} in {source} is a value, not a table")
        table = nxt
    table[parts[-1]] = value


def with_overrides(raw: dict[str, Any], overrides: typing.Sequence[str]) -> dict[str, Any]:
    """A copy of ``raw`` with overrides applied."""
    out = copy.deepcopy(raw)
    for override in overrides:
        apply_override(out, override)
    return out


def _convert(value: Any, struct_type: type, source: str, table: str) -> Any:
    if not isinstance(value, dict):
        raise ConfigError(f"{source}: {table} must be a table, got {type(value).__name__}")
    try:
        return msgspec.convert(value, struct_type, strict=True)
    except msgspec.ValidationError as exc:
        raise ConfigError(_explain(str(exc), struct_type, source, table)) from None


_AT = re.compile(r"^(?P<what>.*?)(?: - at `\$(?P<path>[^`]*)`)?$")


def _explain(message: str, struct_type: type, source: str, table: str) -> str:
    """Turn msgspec's validation message into one that names the file and the full key path."""
    match = _AT.match(message)
    what = match.group("what") if match else message
    sub = (match.group("path") or "") if match else ""
    sub = sub.lstrip(".")
    where = ".".join(p for p in (table, sub) if p)
    unknown = re.match(r"Object contains unknown field `(.+)`", what)
    if unknown:
        allowed = _fields_at(struct_type, sub)
        hint = f"; allowed keys: {', '.join(allowed)}" if allowed else ""
        return f"{source}: unknown key '{where}.{unknown.group(1)}'{hint}"
    missing = re.match(r"Object missing required field `(.+)`", what)
    if missing:
        return f"{source}: missing required key '{where}.{missing.group(1)}'"
    enum = re.match(r"Invalid enum value (.+)", what)
    if enum:
        choices = _literal_choices(struct_type, sub)
        hint = f"; expected one of {', '.join(map(repr, choices))}" if choices else ""
        return f"{source}: key '{where}': invalid value {enum.group(1)}{hint}"
    return f"{source}: key '{where}': {what[0].lower() + what[1:] if what else what}"


def _type_at(struct_type: Any, sub: str) -> Any:
    current = struct_type
    for part in [p for p in re.split(r"\.|\[\d+\]", sub) if p]:
        current = _unwrap_optional(current)
        if isinstance(current, type) and issubclass(current, msgspec.Struct):
            hints = typing.get_type_hints(current)
            if part not in hints:
                return None
            current = hints[part]
        elif typing.get_origin(current) is dict:
            current = typing.get_args(current)[1]
        else:
            return None
    return _unwrap_optional(current)


def _unwrap_optional(tp: Any) -> Any:
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    if typing.get_origin(tp) in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        return args[0] if len(args) == 1 else tp
    return tp


def _fields_at(struct_type: type, sub: str) -> list[str]:
    tp = _type_at(struct_type, sub)
    if isinstance(tp, type) and issubclass(tp, msgspec.Struct):
        return list(tp.__struct_fields__)
    return []


def _literal_choices(struct_type: type, sub: str) -> tuple[Any, ...]:
    tp = _type_at(struct_type, sub)
    if typing.get_origin(tp) is Literal:
        return typing.get_args(tp)
    return ()
