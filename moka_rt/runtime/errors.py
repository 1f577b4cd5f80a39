"""The runtime's exceptions: one base, specific subclasses with messages a user can act on."""

from __future__ import annotations

import msgspec

UNDECODABLE = (msgspec.DecodeError, msgspec.ValidationError, RecursionError)
"""What decoding a bad payload raises: msgspec's errors, and RecursionError for nesting deeper
than the interpreter's recursion limit (a 3 KB payload of nested arrays does it)."""


class RuntimeKernelError(Exception):
    """Base of every error raised by the runtime kernel."""


class ConfigError(RuntimeKernelError):
    """A config file or override is wrong; the message names the file, the key and what was
    expected."""


class CallError(RuntimeKernelError):
    """A call to another actor's method did not give a result."""

    def __init__(self, actor: str, method: str, message: str) -> None:
        super().__init__(f"{actor}/{method}: {message}")
        self.actor = actor
        self.method = method


class CallTimeout(CallError):
    """No reply within the timeout."""


class NoSuchActor(CallError):
    """No actor of that name serves requests on this runtime."""


class RemoteError(CallError):
    """The remote method raised; ``remote_type`` and ``remote_message`` are its exception."""

    def __init__(self, actor: str, method: str, remote_type: str, remote_message: str) -> None:
        super().__init__(actor, method, f"{remote_type}: {remote_message}")
        self.remote_type = remote_type
        self.remote_message = remote_message


class BadReply(CallError):
    """The reply did not decode as the expected type."""


class GoalError(RuntimeKernelError):
    """A long action failed, was cancelled, or its actor went away."""

    def __init__(self, actor: str, method: str, status: str, message: str) -> None:
        super().__init__(f"{actor}/{method} goal {status}: {message}")
        self.actor = actor
        self.method = method
        self.status = status
        self.reason = message
