"""Zenoh key expressions of MOKA-RT: the one place where key names are spelled (DESIGN.md 3).

| key | what |
|---|---|
| ``<ns>/alive/<actor>`` | liveliness token of a running actor |
| ``<ns>/clock`` | runtime time |
| ``<ns>/camera/<camera>/rgbd`` | camera frames |
| ``<ns>/robot/state`` | robot state |
| ``<ns>/robot/command`` | end-effector command |
| ``<ns>/rpc/<actor>/<method>`` | request/reply |
| ``<ns>/goal/<actor>/<goal_id>`` | progress and result of a long action |
| ``<ns>/events/<actor>`` | structured log events |
| ``<ns>/metrics/<actor>`` | periodic figures |
"""

from __future__ import annotations

import re
from dataclasses import dataclass

_NAME = re.compile(r"^[A-Za-z0-9_\-]+$")


def check_name(kind: str, name: str) -> str:
    """Return ``name`` if it is a valid single key chunk, else raise ``ValueError``."""
    if not _NAME.match(name):
        raise ValueError(
            f"invalid {kind} name {name!r}: use letters, digits, '_' or '-' (no '/', '*', '$')"
        )
    return name


@dataclass(frozen=True)
class Keys:
    """Key expressions under one namespace."""

    namespace: str = "moka"

    def __post_init__(self) -> None:
        for chunk in self.namespace.split("/"):
            check_name("namespace", chunk)

    def alive(self, actor: str = "*") -> str:
        return f"{self.namespace}/alive/{actor}"

    def actor_of_alive(self, key: str) -> str:
        """The actor name of a liveliness key."""
        return key.rsplit("/", 1)[-1]

    @property
    def clock(self) -> str:
        return f"{self.namespace}/clock"

    def camera(self, camera: str) -> str:
        return f"{self.namespace}/camera/{camera}/rgbd"

    @property
    def robot_state(self) -> str:
        return f"{self.namespace}/robot/state"

    @property
    def robot_command(self) -> str:
        return f"{self.namespace}/robot/command"

    def rpc(self, actor: str, method: str = "**") -> str:
        return f"{self.namespace}/rpc/{actor}/{method}"

    def goal(self, actor: str, goal_id: str) -> str:
        return f"{self.namespace}/goal/{actor}/{goal_id}"

    def events(self, actor: str = "*") -> str:
        return f"{self.namespace}/events/{actor}"

    def metrics(self, actor: str = "*") -> str:
        return f"{self.namespace}/metrics/{actor}"

    def absolute(self, key: str) -> str:
        """``key`` under this namespace unless it already starts with it."""
        if key.startswith(self.namespace + "/"):
            return key
        return f"{self.namespace}/{key.lstrip('/')}"
