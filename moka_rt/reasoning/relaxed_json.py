"""A forgiving JSON reader for what VLMs write.

Reads standard JSON plus the usual slips: ``//``, ``#`` and ``/* */`` comments, trailing
commas, missing commas between members, single-quoted strings, Python ``True``/``False``/
``None``, bare (unquoted) keys and words, and typographic quotes. :func:`find_values` locates
every JSON object or list in free text (code fences first). All failures raise
:class:`~moka_rt.reasoning.errors.ParseError`; nothing else escapes.
"""

from __future__ import annotations

import re
from functools import lru_cache
from typing import Any, NamedTuple

from moka_rt.reasoning.errors import ParseError

MAX_DEPTH = 20
MAX_TEXT = 50_000
MAX_FAILED_STARTS = 500
"""Failed parse attempts after which :func:`find_values` stops looking (bounds the work)."""

_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_BARE_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_ \-]{0,80}?(?=[ \t]*:)")
_BARE_WORD = re.compile(r"[A-Za-z_][^,\]\}\n#]{0,120}?(?=[ \t]*(?:,|\]|\}|\n|//|#|$))")
_FENCE = re.compile(r"```[ \t]*[A-Za-z0-9_+-]*[^\n`]*\n?(.*?)(?:```|\Z)", re.DOTALL)
_HEX4 = re.compile(r"[0-9a-fA-F]{4}")
_SPACE = re.compile(r"\s+")
_OPEN = re.compile(r"[\[{]")
_PLAIN = {'"': re.compile(r'[^"\\]+'), "'": re.compile(r"[^'\\]+")}
_WORDS = {"true": True, "false": False, "null": None, "none": None}
_ESCAPES = {"n": "\n", "t": "\t", "r": "\r", "b": "\b", "f": "\f", "/": "/", "\\": "\\"}
_TYPOGRAPHIC = str.maketrans({"\u201c": '"', "\u201d": '"', "\u2018": "'", "\u2019": "'"})


class Found(NamedTuple):
    """A JSON value found in a text; ``fenced`` when it sat inside a code fence."""

    value: Any
    start: int
    end: int
    fenced: bool


class _Reader:
    def __init__(self, text: str) -> None:
        self.text = text
        self.pos = 0

    def fail(self, what: str) -> ParseError:
        snippet = self.text[self.pos : self.pos + 20]
        return ParseError(f"invalid JSON at character {self.pos} ({snippet!r}): {what}")

    def skip(self) -> None:
        text, n = self.text, len(self.text)
        while self.pos < n:
            ch = text[self.pos]
            if ch.isspace():
                space = _SPACE.match(text, self.pos)
                self.pos = space.end() if space else self.pos + 1
            elif ch == "#" or text.startswith("//", self.pos):
                end = text.find("\n", self.pos)
                self.pos = n if end < 0 else end + 1
            elif text.startswith("/*", self.pos):
                end = text.find("*/", self.pos + 2)
                self.pos = n if end < 0 else end + 2
            else:
                return

    def value(self, depth: int) -> Any:
        if depth > MAX_DEPTH:
            raise self.fail(f"nested deeper than {MAX_DEPTH} levels")
        self.skip()
        if self.pos >= len(self.text):
            raise self.fail("the text ended where a value was expected")
        ch = self.text[self.pos]
        if ch == "{":
            return self.object(depth)
        if ch == "[":
            return self.array(depth)
        if ch in "\"'":
            return self.string()
        number = _NUMBER.match(self.text, self.pos)
        if number:
            self.pos = number.end()
            literal = number.group()
            return float(literal) if any(c in literal for c in ".eE") else int(literal)
        word = _BARE_WORD.match(self.text, self.pos)
        if word:
            self.pos = word.end()
            literal = word.group().strip()
            return _WORDS.get(literal.lower(), literal)
        raise self.fail("expected a value")

    def string(self) -> str:
        quote = self.text[self.pos]
        self.pos += 1
        out: list[str] = []
        text, n = self.text, len(self.text)
        plain = _PLAIN[quote]
        while self.pos < n:
            chunk = plain.match(text, self.pos)
            if chunk:
                out.append(chunk.group())
                self.pos = chunk.end()
                continue
            ch = text[self.pos]
            if ch == quote:
                self.pos += 1
                return "".join(out)
            if ch == "\\" and self.pos + 1 < n:
                nxt = text[self.pos + 1]
                code = self._unicode_escape(self.pos)
                if code is not None:
                    low = self._unicode_escape(self.pos + 6)
                    if 0xD800 <= code < 0xDC00 and low is not None and 0xDC00 <= low < 0xE000:
                        out.append(chr(0x10000 + ((code - 0xD800) << 10) + (low - 0xDC00)))
                        self.pos += 12
                    else:
                        out.append(chr(code))
                        self.pos += 6
                    continue
                out.append(_ESCAPES.get(nxt, nxt))
                self.pos += 2
                continue
        raise self.fail("a string is not closed")

    def _unicode_escape(self, at: int) -> int | None:
        digits = self.text[at + 2 : at + 6]
        if self.text.startswith("\\u", at) and _HEX4.fullmatch(digits):
            return int(digits, 16)
        return None

    def key(self) -> str:
        ch = self.text[self.pos]
        if ch in "\"'":
            return self.string()
        number = _NUMBER.match(self.text, self.pos)
        if number:
            self.pos = number.end()
            return number.group()
        bare = _BARE_KEY.match(self.text, self.pos)
        if bare:
            self.pos = bare.end()
            return bare.group().strip()
        raise self.fail("expected a key")

    def object(self, depth: int) -> dict[str, Any]:
        self.pos += 1
        members: dict[str, Any] = {}
        while True:
            self.skip()
            if self.pos >= len(self.text):
                raise self.fail("an object is not closed with '}'")
            if self.text[self.pos] == "}":
                self.pos += 1
                return members
            key = self.key()
            self.skip()
            if not self.text.startswith(":", self.pos):
                raise self.fail(f"expected ':' after the key {key!r}")
            self.pos += 1
            members[key] = self.value(depth + 1)
            self.skip()
            if self.text.startswith(",", self.pos):
                self.pos += 1

    def array(self, depth: int) -> list[Any]:
        self.pos += 1
        items: list[Any] = []
        while True:
            self.skip()
            if self.pos >= len(self.text):
                raise self.fail("a list is not closed with ']'")
            if self.text[self.pos] == "]":
                self.pos += 1
                return items
            items.append(self.value(depth + 1))
            self.skip()
            if self.text.startswith(",", self.pos):
                self.pos += 1


def loads(text: str) -> Any:
    """Read one relaxed-JSON value that makes up all of ``text`` (surrounding space allowed)."""
    reader = _Reader(text.translate(_TYPOGRAPHIC))
    value = reader.value(0)
    reader.skip()
    if reader.pos != len(reader.text):
        raise reader.fail("unexpected text after the value")
    return value


def _scan(text: str, offset: int, fenced: bool) -> list[Found]:
    found: list[Found] = []
    reader = _Reader(text)
    pos = failures = 0
    while failures < MAX_FAILED_STARTS:
        opening = _OPEN.search(text, pos)
        if opening is None:
            break
        start = reader.pos = opening.start()
        try:
            value = reader.value(0)
        except ParseError:
            pos, failures = start + 1, failures + 1
            continue
        found.append(Found(value, offset + start, offset + reader.pos, fenced))
        pos = reader.pos
    return found


@lru_cache(maxsize=16)
def find_values(text: str) -> tuple[Found, ...]:
    """Every JSON object or list in ``text``: those in code fences first, then the rest, each
    group in document order. Values nested in a found value are not listed again."""
    if len(text) > MAX_TEXT:
        raise ParseError(f"the reply is {len(text)} characters long; at most {MAX_TEXT} are read")
    text = text.translate(_TYPOGRAPHIC)
    fenced: list[Found] = []
    outside: list[str] = []
    last = 0
    for match in _FENCE.finditer(text):
        fenced.extend(_scan(match.group(1), match.start(1), fenced=True))
        outside.append(text[last : match.start()])
        outside.append(" " * (match.end() - match.start()))
        last = match.end()
    outside.append(text[last:])
    return (*fenced, *_scan("".join(outside), 0, fenced=False))
