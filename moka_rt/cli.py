"""The ``moka-rt`` command line."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import sys
from collections.abc import Callable

from moka_rt.runtime.config import load_config
from moka_rt.runtime.errors import ConfigError

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"


def _config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", help="runtime config (TOML)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key for this run (repeatable), e.g. "
        "--set reasoning.vlm.backend=openai",
    )


def cmd_run(args: argparse.Namespace) -> int:
    from moka_rt.runtime.launcher import launch

    loaded = load_config(args.config, args.overrides)
    return asyncio.run(launch(loaded))


def cmd_attach(args: argparse.Namespace) -> int:
    from moka_rt.runtime.group import host_group, setup_process_logging

    loaded = load_config(args.config, args.overrides)
    if args.group not in loaded.groups:
        raise ConfigError(
            f"{args.config}: no group {args.group!r}; groups: {', '.join(loaded.groups)}"
        )
    setup_process_logging("info")
    return asyncio.run(host_group(loaded, args.group, args.connect))


def _namespace_and_connect(args: argparse.Namespace) -> tuple[str, list[str], dict]:
    """Namespace, router endpoints and (with ``[runtime.security]``) the session's security
    settings, authenticating as the group or user named by ``--as``."""
    namespace, connect, security = args.namespace, args.connect, {}
    if args.config:
        from moka_rt.runtime.security import session_settings

        loaded = load_config(args.config, [], resolve_actors=False)
        namespace = namespace or loaded.runtime.namespace
        connect = connect or loaded.runtime.listen
        if loaded.runtime.security.enabled:
            if not args.as_user:
                raise ConfigError(
                    f"{args.config}: the runtime is secured; give --as NAME (a "
                    "group or user of its password file) to authenticate"
                )
            security = session_settings(
                loaded.runtime.security,
                role="group",
                name=args.as_user,
                namespace=loaded.runtime.namespace,
                groups=loaded.group_actors(),
            )
    return namespace or "moka", connect or [DEFAULT_ROUTER], security


def cmd_ls(args: argparse.Namespace) -> int:
    from moka_rt.runtime.tools import format_actor_table, list_actors

    namespace, connect, security = _namespace_and_connect(args)
    rows = asyncio.run(list_actors(connect, namespace, security=security))
    print(json.dumps(rows, indent=2) if args.json else format_actor_table(rows))
    return 0


def cmd_echo(args: argparse.Namespace) -> int:
    from moka_rt.runtime.tools import echo

    namespace, connect, security = _namespace_and_connect(args)
    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(
            echo(
                connect,
                namespace,
                args.key,
                count=args.count,
                duration_s=args.duration,
                security=security,
            )
        )
    return 0


def _remote_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="take the namespace and router endpoint from this config")
    p.add_argument("--namespace", help="key namespace (default: moka)")
    p.add_argument("--connect", action="append", help=f"router endpoint (default {DEFAULT_ROUTER})")
    p.add_argument(
        "--as",
        dest="as_user",
        default="",
        help="with a secured config: authenticate as this group or user",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="moka-rt", description="MOKA as an asynchronous actor runtime over Zenoh."
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="start a runtime config: router, process groups, the job")
    _config_args(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("attach", help="run one process group of a config on this machine")
    _config_args(p)
    p.add_argument("--group", required=True, help="the group to run")
    p.add_argument(
        "--connect",
        action="append",
        required=True,
        metavar="ENDPOINT",
        help="the router, e.g. tcp/192.0.2.10:7447",
    )
    p.set_defaults(func=cmd_attach)

    p = sub.add_parser("ls", help="list the live actors")
    _remote_args(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_ls)

    p = sub.add_parser("echo", help="print the decoded messages on a key expression")
    p.add_argument("key", help="key expression, relative to the namespace (e.g. robot/state)")
    _remote_args(p)
    p.add_argument("--count", type=int, default=0, help="stop after N messages")
    p.add_argument("--duration", type=float, default=0.0, help="stop after S seconds")
    p.set_defaults(func=cmd_echo)

    for name, (help_text, register) in EXTRA_COMMANDS.items():
        p = sub.add_parser(name, help=help_text)
        register(p)
    return parser


def _register_eval(p: argparse.ArgumentParser) -> None:
    from moka_rt.evaluation.cli import register

    register(p)


def _register_collect(p: argparse.ArgumentParser) -> None:
    from moka_rt.evaluation.collect_cli import register

    register(p)


def _register_tasks(p: argparse.ArgumentParser) -> None:
    from moka_rt.sim.cli import register_tasks

    register_tasks(p)


def _register_scene(p: argparse.ArgumentParser) -> None:
    from moka_rt.sim.cli import register_scene

    register_scene(p)


def _register_train(p: argparse.ArgumentParser) -> None:
    from moka_rt.policy.cli import register_train

    register_train(p)


def _register_router(p: argparse.ArgumentParser) -> None:
    from moka_rt.runtime.router import register

    register(p)


def _register_parse_reply(p: argparse.ArgumentParser) -> None:
    # Handled before argparse in main(); listed here for --help.
    p.add_argument("--stage", help="plan|motion|single|check (see `moka-rt parse-reply -h`)")


EXTRA_COMMANDS: dict[str, tuple[str, Callable[[argparse.ArgumentParser], None]]] = {
    "eval": (
        "evaluate MOKA (or, with --policy, a distilled student) on simulated tasks and seeds",
        _register_eval,
    ),
    "collect": (
        "record successful simulated MOKA episodes into a LeRobot dataset (lockstep, workers)",
        _register_collect,
    ),
    "tasks": ("list the simulated tasks and their subtasks", _register_tasks),
    "scene": ("render a task's top view with object names to a PNG", _register_scene),
    "train": ("distil a student policy from a demonstration dataset", _register_train),
    "router": (
        "a standalone Zenoh router for a config (its endpoints and security) until Ctrl-C",
        _register_router,
    ),
    "parse-reply": (
        "parse a VLM reply from stdin: canonical JSON (exit 0) or what is wrong (exit 1)",
        _register_parse_reply,
    ),
}
"""Subcommands of the MOKA library."""


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["parse-reply"]:
        from moka_rt.reasoning.parse_cli import main as parse_reply

        return parse_reply(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"moka-rt: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
