"""Errors raised when a VLM reply cannot be used.

Their messages are written for the VLM: on a re-ask the message is sent back verbatim, so each
says what was wrong and what was expected, in the terms of the prompt (labels, tiles, keys).
"""

from __future__ import annotations


class ReplyError(Exception):
    """A VLM reply that cannot be turned into a plan or a motion."""


class ParseError(ReplyError):
    """No usable JSON could be found in the reply text."""


class ValidationError(ReplyError):
    """The reply's JSON was read, but its content breaks the rules of the prompt.

    ``problems`` lists every problem found, so that one re-ask can fix them all.
    """

    def __init__(self, problems: list[str] | tuple[str, ...]) -> None:
        self.problems = tuple(problems)
        super().__init__(" ".join(self.problems))
