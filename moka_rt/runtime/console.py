"""What ``moka-rt`` shows a person: one line per event, actor joins and leaves, outcomes."""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO

from moka_rt import msgs

_COLOURS = {"debug": "\033[2m", "info": "", "warning": "\033[33m", "error": "\033[31m"}
_RESET = "\033[0m"


class Console:
    """Writes timestamped lines to a terminal (colour only when it is one)."""

    def __init__(self, stream: TextIO | None = None, *, min_level: str = "info") -> None:
        self.stream = stream or sys.stdout
        self.colour = hasattr(self.stream, "isatty") and self.stream.isatty()
        order = ["debug", "info", "warning", "error"]
        self._shown = set(order[order.index(min_level) :])

    def line(self, text: str, *, level: str = "info") -> None:
        stamp = time.strftime("%H:%M:%S")
        if self.colour and _COLOURS.get(level):
            text = f"{_COLOURS[level]}{text}{_RESET}"
        self.stream.write(f"{stamp} {text}\n")
        self.stream.flush()

    def event(self, event: msgs.Event) -> None:
        if event.level not in self._shown:
            return
        self.line(f"[{event.actor}] {event.message}", level=event.level)


def summarise(value: Any, limit: int = 64) -> Any:
    """A printable version of a decoded message: bytes become their length."""
    if isinstance(value, bytes | bytearray | memoryview):
        return f"<{len(value)} bytes>"
    if isinstance(value, dict):
        return {k: summarise(v, limit) for k, v in value.items()}
    if isinstance(value, list):
        if len(value) > limit:
            return [summarise(v, limit) for v in value[:limit]] + [f"... {len(value)} items"]
        return [summarise(v, limit) for v in value]
    return value
